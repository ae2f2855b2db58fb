"""The load callback as a compiled C function: no Python per ``mj_step`` (private to the M4 scene).

The Python ``mjcb_passive`` of :class:`~tetherlab.solvers.mujoco.tether.TetherScene` costs
~7 µs per ``mj_step`` at 21 vertices of which only ~1.3 µs is the loads' arithmetic: MuJoCo's
trampoline (GIL, wrapping m and d, ~1.6 µs), the method calls, numba's argument unboxing and
the Python wrappers of ``mj_objectVelocity``/``mj_applyFT``. :func:`compiled_loads` installs a
numba ``cfunc`` instead that does the same operations in the same order, bit for bit:
``mj_objectVelocity`` of the ROV, :func:`~tetherlab.solvers.mujoco.loads.passive_loads`
into ``qfrc_passive``, ``mj_applyFT`` of every ROV-held vertex's force (MuJoCo's own C
functions). Measured on paper_acceleration: 10 µs less per mj_step at 21 and 41 vertices
(full/bare 1.40 → 1.29 and 1.31 → 1.25 in one run, interleaved).

A C callback has no user data, so the scene's arrays are *registered* in one process-global
block of addresses (:data:`_BLOCK`; the callback is process-global too) and the callback
reads them from there. The registration is refreshed by :meth:`Registration.sync`, which the
scene calls right before every ``mj_step``/``mj_forward`` while the compiled callback is
installed (a rebuild makes new arrays); the callback does nothing for any other ``mjData``
(another model in the process) or once the block is disabled (on leaving
:func:`compiled_loads`).

The cfunc is in numba's on-disk cache (compiling it costs ~1 s, once): it bakes no address of
this process. MuJoCo's functions are named external symbols (resolved when the code is loaded,
after :func:`llvmlite.binding.load_library_permanently` of MuJoCo's library) and the block is the
external symbol ``tetherlab_m4_block``, which each process maps to its own block with
:func:`llvmlite.binding.add_symbol` before the cfunc is loaded.

Only the prescribed-vehicle scene uses it (a body scenario, a settling phase or an external ROV
wrench keep the Python callback).
"""

from __future__ import annotations

import contextlib
import glob
import logging
import os
from collections.abc import Callable, Iterator
from typing import Any, Protocol

import llvmlite.binding as llvm
import mujoco
import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from tetherlab.solvers.mujoco.loads import passive_loads



class TetherScene(Protocol):
    """What this module reads and sets of :class:`tetherlab.solvers.mujoco.tether.TetherScene`
    (a protocol, so this module, which the scene imports, does not import the scene)."""

    model: Any
    data: Any
    time: float
    load_damping: float
    rov_id: int
    coupling: Any
    external_rov_wrench: Any
    cb_calls: int
    compiled_registration: Any
    _largs: Any
    _pvec: Any

    def _load_args(self) -> Any: ...

log = logging.getLogger(__name__)

# slots of the registration block
(_DATA, _ENABLED, _CALLS, _XPOS, _XMAT, _VBODY, _VLOC, _QVEL, _FREE, _FREE_DOF, _HELD, _ORIGIN, _ROVVEL, _REST, _X,
 _V, _F, _QFRC, _PVEC, _ZERO3, _NBODY, _N, _NE, _NFREE, _NHELD, _NV, _ROV, _NP) = range(28)
_SLOTS = 32
#: the registration block (addresses and sizes, int64), then 4 float64 slots (time, damping):
#: process-global, the address of the external symbol ``tetherlab_m4_block``
_BLOCK = np.zeros(_SLOTS + 4, dtype=np.int64)
_FLOATS = _BLOCK[_SLOTS:].view(np.float64)
_ZERO = np.zeros(3)
_SYMBOL = "tetherlab_m4_block"
_CFUNC: Any = None
_UNAVAILABLE = False


@intrinsic
def _f64(typingctx: Any, addr: types.Type) -> Any:
    """An int64 address as a float64 pointer."""
    sig = types.CPointer(types.float64)(types.int64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))
    return sig, codegen


@intrinsic
def _i64(typingctx: Any, addr: types.Type) -> Any:
    """An int64 address as an int64 pointer."""
    sig = types.CPointer(types.int64)(types.int64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))
    return sig, codegen


@intrinsic
def _i32(typingctx: Any, addr: types.Type) -> Any:
    """An int64 address as an int32 pointer."""
    sig = types.CPointer(types.int32)(types.int64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))
    return sig, codegen


@intrinsic
def _block(typingctx: Any) -> Any:
    """The address of the external symbol ``tetherlab_m4_block`` (this process's :data:`_BLOCK`)."""
    sig = types.int64()

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        module = builder.module
        gv = module.globals.get(_SYMBOL)
        if gv is None:
            gv = ir.GlobalVariable(module, ir.IntType(64), name=_SYMBOL)
            gv.linkage = "external"
        return builder.ptrtoint(gv, ir.IntType(64))
    return sig, codegen


@intrinsic
def _address(typingctx: Any, ptr: types.Type) -> Any:
    """A pointer as its int64 address."""
    sig = types.int64(types.voidptr)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.ptrtoint(args[0], context.get_value_type(types.int64))
    return sig, codegen


def _mujoco_library_path() -> str | None:
    """MuJoCo's shared library beside the Python bindings (None: not found)."""
    here = os.path.dirname(mujoco.__file__)
    found = sorted(glob.glob(os.path.join(here, "libmujoco.so*")) + glob.glob(os.path.join(here, "libmujoco*.dylib"))
                   + glob.glob(os.path.join(here, "mujoco.dll")))
    return found[0] if found else None


_INT = types.intc
_object_velocity = types.ExternalFunction(
    "mj_objectVelocity", types.void(types.voidptr, types.voidptr, _INT, _INT, types.CPointer(types.float64), _INT))
_apply_ft = types.ExternalFunction(
    "mj_applyFT", types.void(types.voidptr, types.voidptr, types.CPointer(types.float64),
                             types.CPointer(types.float64), types.CPointer(types.float64), _INT,
                             types.CPointer(types.float64)))
_BODY = int(mujoco.mjtObj.mjOBJ_BODY)


def _callback(m: Any, d: Any) -> None:  # pragma: no cover - compiled; runs inside mj_step
    carray = numba.carray
    block = _block()
    b = carray(_i64(block), (_SLOTS,))
    if b[_ENABLED] == 0 or _address(d) != b[_DATA]:
        return
    fl = carray(_f64(block + 8 * _SLOTS), (4,))
    nbody, n, nfree, nheld, nv = b[_NBODY], b[_N], b[_NFREE], b[_NHELD], b[_NV]
    rov = np.intc(b[_ROV])
    if nheld > 0:
        _object_velocity(m, d, np.intc(_BODY), rov, _f64(b[_ROVVEL]), np.intc(0))
    passive_loads(carray(_f64(b[_PVEC]), (b[_NP],)), fl[0], carray(_f64(b[_XPOS]), (nbody, 3)),
                  carray(_f64(b[_XMAT]), (nbody, 9)), carray(_i32(b[_VBODY]), (n,)),
                  carray(_f64(b[_VLOC]), (n, 3)), carray(_f64(b[_QVEL]), (nv,)), carray(_i64(b[_FREE]), (nfree,)),
                  carray(_i64(b[_FREE_DOF]), (nfree, 3)), carray(_i64(b[_HELD]), (nheld,)),
                  carray(_f64(b[_ORIGIN]), (3,)), carray(_f64(b[_ROVVEL]), (6,)),
                  carray(_f64(b[_REST]), (b[_NE],)), fl[1], carray(_f64(b[_X]), (n, 3)),
                  carray(_f64(b[_V]), (n, 3)), carray(_f64(b[_F]), (n, 3)), carray(_f64(b[_QFRC]), (nv,)))
    held = carray(_i64(b[_HELD]), (nheld,))
    for j in range(nheld):
        i = held[j]
        _apply_ft(m, d, _f64(b[_F] + 24 * i), _f64(b[_ZERO3]), _f64(b[_X] + 24 * i), rov, _f64(b[_QFRC]))
    b[_CALLS] += 1


def _build_cfunc() -> Any:
    """Map the symbols of this process, then load (or compile, once) the callback; None without MuJoCo's library."""
    path = _mujoco_library_path()
    if path is None:  # pragma: no cover
        return None
    llvm.load_library_permanently(path)
    llvm.add_symbol(_SYMBOL, int(_BLOCK.ctypes.data))
    return numba.cfunc(types.void(types.voidptr, types.voidptr), cache=True)(_callback)


def compiled_callback() -> Any:
    """The compiled ``mjcb_passive`` (a numba cfunc), or None when it cannot be built here."""
    global _CFUNC, _UNAVAILABLE
    if _CFUNC is None and not _UNAVAILABLE:
        try:
            _CFUNC = _build_cfunc()
        except Exception as exc:  # pragma: no cover - a platform where MuJoCo's symbols cannot be linked
            log.warning("compiled MuJoCo load callback unavailable (%s: %s); using the Python one",
                        type(exc).__name__, str(exc).strip().splitlines()[0] if str(exc).strip() else "")
            _CFUNC = None
        _UNAVAILABLE = _CFUNC is None
    return _CFUNC


def _pointer(a: np.ndarray, dtype: type) -> int:
    if a.dtype != dtype or not a.flags.c_contiguous:
        raise ValueError(f"compiled callback: array of {a.dtype} (contiguous {a.flags.c_contiguous}), needs {dtype}")
    return int(a.ctypes.data)


class Registration:
    """The scene's arrays in the block; :meth:`sync` before every ``mj_step``/``mj_forward``."""

    def __init__(self, scene: TetherScene) -> None:
        self.scene = scene
        self.key: tuple | None = None
        self.calls = 0
        self.keep: tuple = ()   # the arrays whose addresses are in the block (kept alive)

    def sync(self) -> None:
        """Register the scene's current model, data and arrays (when they changed); time and damping."""
        sc = self.scene
        state, outputs, _ = sc._load_args()
        if self.key is None or self.key[0] is not sc._largs:
            self._register(state, outputs)
        _FLOATS[0] = sc.time
        _FLOATS[1] = sc.load_damping()

    def _register(self, state: tuple, outputs: tuple) -> None:
        sc = self.scene
        d = sc.data
        xpos, xmat, vbody, vloc, qvel, free, free_dof, held, origin, rovvel, rest = state
        X, V, F = outputs
        qfrc = d.qfrc_passive
        b = _BLOCK
        b[_ENABLED] = 0
        b[_XPOS], b[_XMAT], b[_QVEL], b[_QFRC] = (_pointer(a, np.float64) for a in (xpos, xmat, qvel, qfrc))
        b[_VBODY], b[_VLOC] = _pointer(vbody, np.int32), _pointer(vloc, np.float64)
        b[_FREE], b[_FREE_DOF], b[_HELD] = (_pointer(a, np.int64) for a in (free, free_dof, held))
        b[_ORIGIN], b[_ROVVEL], b[_REST] = (_pointer(a, np.float64) for a in (origin, rovvel, rest))
        b[_X], b[_V], b[_F] = (_pointer(a, np.float64) for a in (X, V, F))
        b[_PVEC], b[_ZERO3] = _pointer(sc._pvec, np.float64), _pointer(_ZERO, np.float64)
        b[_NBODY], b[_N], b[_NE], b[_NFREE], b[_NHELD] = xpos.shape[0], X.shape[0], rest.shape[0], free.shape[0], \
            held.shape[0]
        b[_NV], b[_ROV], b[_NP] = qvel.shape[0], sc.rov_id, sc._pvec.shape[0]
        if held.shape[0] and (sc.rov_id < 0 or origin.shape != (3,)):
            raise ValueError("compiled callback: ROV-held vertices without an ROV body")
        b[_DATA] = int(d._address)
        self.keep = (state, outputs, qfrc, d, sc.model)
        self.key = (sc._largs,)
        b[_ENABLED] = 1


@contextlib.contextmanager
def passive_callback(callback: Callable[[mujoco.MjModel, mujoco.MjData], None] | None) -> Iterator[None]:
    """Install ``callback`` as the process-global ``mjcb_passive`` and always restore the previous one.

    Parameters
    ----------
    callback : callable or None
        ``callback(model, data)``; it adds its forces to ``data.qfrc_passive``.
    """
    previous = mujoco.get_mjcb_passive()
    mujoco.set_mjcb_passive(callback)
    try:
        yield
    finally:
        mujoco.set_mjcb_passive(previous)


@contextlib.contextmanager
def compiled_loads(scene: TetherScene) -> Iterator[bool]:
    """Install the compiled load callback for ``scene`` (yields True), or leave the callback as it
    is (yields False: a body, an external ROV wrench, or no compiled callback on this platform).

    On leaving, the block is disabled, the scene's compiled call count is added to
    ``scene.cb_calls`` and the previous callback is restored.
    """
    cfunc = compiled_callback() if scene.coupling is None and scene.external_rov_wrench is None else None
    if cfunc is None:
        yield False
        return
    reg = Registration(scene)
    reg.sync()
    calls0 = int(_BLOCK[_CALLS])
    scene.compiled_registration = reg
    try:
        with passive_callback(cfunc.ctypes):
            yield True
    finally:
        _BLOCK[_ENABLED] = 0
        scene.compiled_registration = None
        scene.cb_calls += int(_BLOCK[_CALLS]) - calls0
        reg.keep = ()
