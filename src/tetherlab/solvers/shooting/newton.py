"""Single and multiple shooting of M1 at one time node: damped Newton, FD Jacobian, predictor."""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.frames import unit
from tetherlab.statics import ROUND_OFF_FACTOR
from tetherlab.solvers.shooting import kernel as K
from tetherlab.solvers.shooting.node import NodeProblem, NodeSolution, _NewtonFailure, _twist_of, segment_nodes

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)


class _Layout:
    """Unknowns and residual rows of single (K = 1) or multiple shooting over K segments.

    x = (p, y_1, …, y_{K−1}): the unknowns at s = 0, then the full states at the interior
    nodes; the rows are the K − 1 continuity blocks (scaled by the state scale and
    ``tol_continuity``), then the winch-end residuals.
    """

    def __init__(self, pb: NodeProblem, segments: int) -> None:
        self.pb = pb
        self.Kseg, self.nodes = segment_nodes(pb, segments)
        self.npar = pb.n_unknowns
        self.ny = pb.ny
        self.sc = pb.state_scale()
        self.xs = np.concatenate([pb.p_scale()] + [self.sc] * (self.Kseg - 1))

    def starts(self, x: FloatArray) -> list[FloatArray]:
        npar, ny = self.npar, self.ny
        return [self.pb.lower_state(x[:npar])] + [x[npar + ny * j: npar + ny * (j + 1)] for j in range(self.Kseg - 1)]

    def seg_res(self, j: int, yend: FloatArray, x: FloatArray) -> FloatArray:
        if j < self.Kseg - 1:
            nxt = x[self.npar + self.ny * j: self.npar + self.ny * (j + 1)]
            return (yend - nxt) / self.sc / self.pb.tol_continuity
        return self.pb.end_residual(yend)

    def row_block(self, j: int) -> slice:
        ny, K = self.ny, self.Kseg
        return slice(ny * j, ny * (j + 1)) if j < K - 1 else slice(ny * (K - 1), ny * (K - 1) + self.npar)


class _Shooter:
    """Single or multiple shooting with damped Newton and a (reusable) FD Jacobian."""

    def __init__(self, opts: dict[str, Any]) -> None:
        self.opts = opts
        self.J: FloatArray | None = None
        self.J_key: tuple[Any, ...] | None = None
        self.cross = np.zeros(4)
        self.xrec = np.zeros((8, 16))
        #: s-integrations over one shooting segment (or the whole cable), FD columns included
        self.shots = 0
        #: Newton iterations of every solve, failed tries included
        self.iterations = 0
        #: solves accepted at a round-off stall (no decrease with a fresh Jacobian, max |R|/tol ≤ 100)
        self.stalls = 0
        #: one line per step that needed a retry with more segments
        self.retries: list[str] = []
        #: the last residual evaluation: (x, recorded nodes, per segment (cross, crossings))
        self._last: tuple[FloatArray, FloatArray, list[tuple[FloatArray, FloatArray]]] | None = None
        #: the accepted x of the last solve and its record (see :meth:`finish`)
        self._accepted: tuple[FloatArray, FloatArray, list[tuple[FloatArray, FloatArray]]] | None = None

    def _integrate(self, pb: NodeProblem, y0: FloatArray, i0: int, i1: int, rec: FloatArray | None = None) -> FloatArray:
        record = 1 if rec is not None else 0
        buf = rec if rec is not None else np.empty((1, pb.ny))
        hk, hc, he = pb.hist
        self.shots += 1
        if pb.flexible and y0[3] == 0.0 and y0[4] == 0.0 and y0[5] == 0.0:
            # a free flexible tip (F = 0): the series start, outside the integration kernel
            y0 = np.array(y0, dtype=float)
            if not K.free_tip_tangent(i0 * pb.h, y0, pb.lp, pb.par, hk, hc, he, np.empty(24)):
                self.cross[:] = (0.0, np.nan, np.nan, 0.0)
                return y0
        return K.integrate(y0, i0, i1, pb.h, 1 if pb.flexible else None, pb.lp, pb.par, hk, hc, he, pb.breaks, buf, record,
                           self.cross, self.xrec, pb.htab)

    def _residual(self, lay: _Layout, x: FloatArray) -> tuple[FloatArray, list[FloatArray]]:
        """Scaled residuals of all segments and the segment end states.

        Every node is recorded on the way (into :attr:`record`, with each segment's waterline
        crossings), so that :meth:`finish` needs no further integration of the accepted x.
        """
        st = lay.starts(x)
        ends = []
        out = []
        rec = np.empty((lay.pb.n_steps + 1, lay.ny))
        seg_cross = []
        for j in range(lay.Kseg):
            ye = self._integrate(lay.pb, st[j], lay.nodes[j], lay.nodes[j + 1], rec)
            if not np.all(np.isfinite(ye)):
                raise FloatingPointError("non-finite state in the s-integration")
            nc = min(int(self.cross[0]), self.xrec.shape[0])
            seg_cross.append((self.cross.copy(), self.xrec[:nc, : 1 + lay.ny].copy()))
            ends.append(ye)
            out.append(lay.seg_res(j, ye, x))
        self._last = (x.copy(), rec, seg_cross)
        return np.concatenate(out), ends

    def _jacobian(self, lay: _Layout, x: FloatArray, r: FloatArray, ends: list[FloatArray]) -> FloatArray:
        """Forward-difference Jacobian; a column re-integrates only the segment it starts."""
        pb, npar, ny = lay.pb, lay.npar, lay.ny
        n = x.size
        J = np.zeros((r.size, n))
        fd = self.opts["fd_step"]
        for k in range(n):
            hk = fd * max(abs(x[k]), lay.xs[k])
            xp = x.copy()
            xp[k] += hk
            j = 0 if k < npar else 1 + (k - npar) // ny
            s0 = pb.lower_state(xp[:npar]) if j == 0 else xp[npar + ny * (j - 1): npar + ny * j]
            ye = self._integrate(pb, s0, lay.nodes[j], lay.nodes[j + 1])
            rb = lay.row_block(j)
            J[rb, k] = (lay.seg_res(j, ye, xp) - r[rb]) / hk
            if j >= 1:  # the continuity residual of the previous segment
                rp = lay.row_block(j - 1)
                J[rp, k] = (lay.seg_res(j - 1, ends[j - 1], xp) - r[rp]) / hk
        return J

    def solve(self, pb: NodeProblem, x0: FloatArray, segments: int) -> tuple[FloatArray, int, int, float]:
        """Newton on the unknowns x (p, then the interior states for segments > 1).

        Returns
        -------
        x, iterations, jacobian evaluations, final residual (max |R|/tol)
        """
        lay = _Layout(pb, segments)
        Kseg, npar, xs = lay.Kseg, lay.npar, lay.xs

        def residual(x: FloatArray) -> tuple[FloatArray, list[FloatArray]]:
            return self._residual(lay, x)

        def jacobian(x: FloatArray, r: FloatArray, ends: list[FloatArray]) -> FloatArray:
            return self._jacobian(lay, x, r, ends)

        x = np.asarray(x0, dtype=float).copy()
        self._accepted = None
        try:
            r, ends = residual(x)
        except FloatingPointError as exc:
            raise _NewtonFailure(f"predictor: {exc}", math.inf) from None
        accepted_rec = self._last
        norm = float(np.max(np.abs(r)))
        key = (Kseg, x.size, pb.flexible, pb.lower)
        J = self.J if (self.opts["reuse_jacobian"] and self.J_key == key) else None
        fresh = False
        n_jac = 0
        max_step = xs * np.where(np.arange(x.size) < npar, 0.5, 0.5)
        if not pb.flexible and pb.lower in ("pinned", "free"):
            ang = [4, 5] if pb.lower == "pinned" else [3, 4]
            max_step[ang] = 0.3
        it = 0
        while norm > 1.0:
            if it >= self.opts["max_newton"]:
                raise _NewtonFailure(f"no convergence in {it} Newton iterations", norm)
            if J is None:
                J = jacobian(x, r, ends)
                n_jac += 1
                fresh = True
            it += 1
            self.iterations += 1
            try:
                with np.errstate(all="ignore"):
                    step = np.linalg.solve(J, -r)
                if not np.all(np.isfinite(step)):
                    raise np.linalg.LinAlgError
            except np.linalg.LinAlgError:
                raise _NewtonFailure("singular shooting Jacobian", norm) from None
            ratio = float(np.max(np.abs(step) / max_step))
            if ratio > 1.0:
                step = step / ratio
            lam = 1.0
            accepted = False
            while lam > 1e-3:
                try:
                    r_new, ends_new = residual(x + lam * step)
                    n_new = float(np.max(np.abs(r_new)))
                except FloatingPointError:
                    n_new = math.inf
                if np.isfinite(n_new) and (n_new < (0.5 if not fresh else 1.0 - 1e-4 * lam) * norm or n_new <= 1.0):
                    accepted = True
                    accepted_rec = self._last
                    break
                if not fresh:
                    break
                lam *= 0.5
            if not accepted:
                if not fresh:
                    J = None  # stale Jacobian: recompute here and retry
                    continue
                if norm <= ROUND_OFF_FACTOR:
                    # the residual's round-off: within 100 × the tolerances, no decrease is possible
                    self.stalls += 1
                    break
                raise _NewtonFailure(f"line search failed at Newton iteration {it} "
                                     f"(max |R| = {norm:.3g} × the tolerance)", norm)
            dx = lam * step
            x = x + dx
            r, ends, norm = r_new, ends_new, n_new
            fresh = False
        self.J, self.J_key = J, key
        self._accepted = accepted_rec
        return x, it, n_jac, norm

    def finish(self, pb: NodeProblem, x: FloatArray, segments: int) -> NodeSolution:
        """Integrate the converged unknowns once more, recording every node."""
        N = pb.n_steps
        Kseg, nodes = segment_nodes(pb, segments)
        npar, ny = pb.n_unknowns, pb.ny
        first_cross = math.nan
        tz = math.nan
        crossings: list[FloatArray] = []
        acc = self._accepted
        if acc is not None and acc[0].shape == x.shape and np.array_equal(acc[0], x) and len(acc[2]) == Kseg \
                and acc[1].shape == (N + 1, ny):
            rec, seg_cross = acc[1].copy(), acc[2]  # recorded by the residual evaluation of this very x
        else:
            rec = np.empty((N + 1, ny))
            seg_cross = []
            for j in range(Kseg):
                y0 = pb.lower_state(x[:npar]) if j == 0 else x[npar + ny * (j - 1): npar + ny * j]
                self._integrate(pb, y0, nodes[j], nodes[j + 1], rec)
                nc = min(int(self.cross[0]), self.xrec.shape[0])
                seg_cross.append((self.cross.copy(), self.xrec[:nc, : 1 + ny].copy()))
        for cross, xrec in seg_cross:
            crossings += [xrec[c].copy() for c in range(xrec.shape[0])]
            if cross[0] > 0 and not np.isfinite(first_cross):
                first_cross, tz = float(cross[1]), float(cross[2])
        if pb.lower == "free" and not pb.flexible:
            # M_t ≡ 0: the material frame is fixed up to a rigid turn; choose γ(ℓ) = 0
            t = unit(rec[:, 3:6])
            d = rec[:, 12:15]
            g_top = float(_twist_of(t[-1:], d[-1:])[0])
            c, sn = math.cos(-g_top), math.sin(-g_top)
            rec[:, 12:15] = c * d + sn * np.cross(t, d)
            for xc in crossings:
                tc, dc = unit(xc[4:7]), xc[13:16].copy()
                xc[13:16] = c * dc + sn * np.cross(tc, dc)
        s = np.linspace(0.0, pb.length, N + 1)
        if np.isfinite(first_cross):
            wet, entry = first_cross, math.asin(max(-1.0, min(1.0, tz)))
        else:
            wet, entry = (pb.length if rec[0, 2] < 0 else 0.0), math.nan
        return NodeSolution(s=s, y=rec, p=x[:npar].copy(), wet_length=wet, entry_angle=entry, iterations=0,
                            jacobians=0, residual=0.0, segments=Kseg, flexible=pb.flexible,
                            crossings=np.array(sorted(crossings, key=lambda r: r[0])).reshape(-1, 1 + ny))


def _solve_with_fallback(shooter: _Shooter, pb: NodeProblem, sols: list[NodeSolution], segments: int, kl: float,
                         opts: dict[str, Any]) -> NodeSolution:
    """Solve one step; in ``auto`` mode a failure is retried with more segments (twice at most)."""
    tries = [segments]
    if opts["shooting"] == "auto" and not opts["ms_segments"]:
        k = max(2, math.ceil(kl / opts["segment_kappa"])) if segments == 1 else segments
        tries += [2 * k if segments > 1 else k, 4 * k if segments > 1 else 2 * k]
    its = 0
    njs = 0
    F_prev = float(np.max(np.linalg.norm(sols[-1].force, axis=1)))
    for n, seg in enumerate(tries):
        try:
            x, it, nj, res = shooter.solve(pb, _predict(pb, sols, seg), seg)
            its, njs = its + it, njs + nj
            sol = shooter.finish(pb, x, seg)
            # a converged root far from the previous state is another branch, not this one
            F_new = float(np.max(np.linalg.norm(sol.force, axis=1)))
            if not np.all(np.isfinite(sol.y)) or F_new > 10.0 * F_prev + 10.0 * pb.force_scale:
                raise _NewtonFailure(f"implausible jump of the largest internal force ({F_prev:.4g} → {F_new:.4g} N)", res)
            sol.iterations, sol.jacobians, sol.residual = its, njs, res
            return sol
        except _NewtonFailure as exc:
            shooter.J = None
            if n == len(tries) - 1:
                raise
            shooter.retries.append(f"t = {pb.par[K.P_TIME]:.6g} s: {exc.reason} with {seg} segment(s); "
                                   f"retried with {tries[n + 1]}")
            log.info("%s with %d segment(s); retrying with %d", exc.reason, seg, tries[n + 1])
    raise AssertionError("unreachable")


def _predict(pb: NodeProblem, sols: list[NodeSolution], segments: int) -> FloatArray:
    """Predictor for p and the interior states (node-index aligned) from the previous steps.

    Quadratic extrapolation 3x^{i-1} − 3x^{i-2} + x^{i-3} once three steps exist (the error
    O(Δt³) instead of O(Δt²): on paper_acceleration the first residual drops about tenfold,
    one Newton iteration less per step), else linear 2x^{i-1} − x^{i-2}, else x^{i-1}.
    """
    Kseg, nodes = segment_nodes(pb, segments)
    hist = sols[-3:][::-1]  # newest first
    w = {1: (1.0,), 2: (2.0, -1.0), 3: (3.0, -3.0, 1.0)}[len(hist)]

    def ext(vals: list[FloatArray]) -> FloatArray:
        out = w[0] * vals[0]
        for wk, v in zip(w[1:], vals[1:]):
            out = out + wk * v
        return out

    def at(sol: NodeSolution, s: float) -> FloatArray:
        # np.interp of every column, in one go (same formula: slope·(s − s_j) + y_j, clamped)
        xp, fp = sol.s, sol.y
        if s >= xp[-1]:
            return fp[-1].copy()
        if s < xp[0]:
            return fp[0].copy()
        j = int(np.searchsorted(xp, s, side="right")) - 1
        slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
        return slope * (s - xp[j]) + fp[j]

    parts = [ext([pb.p_of_state(sol.y[0]) for sol in hist])]
    for j in range(1, Kseg):
        s = nodes[j] * pb.h
        parts.append(ext([at(sol, s) for sol in hist]))
    return np.concatenate(parts)
