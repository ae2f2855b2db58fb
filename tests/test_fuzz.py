"""Property-based fuzzing of every input path of ``tetherlab run`` (issue #11 item 3).

Malformed scenarios are made from the shipped ones (after ``base`` merging) by one mutation
each: an unknown key, a value of the wrong type, a non-physical or out-of-range value, an
unsafe name, a time grid the methods cannot share, a broken structure (a table replaced, a
section removed, an unknown ``[methods.*]`` table), a broken encoding (UTF-16, latin-1, stray
bytes, NUL); malformed command lines are ``--options`` with bad JSON, JSON that is not an
object, unknown options or wrong-typed values of declared options, and unknown ``--method``
or ``--variant`` names. Each must give exit status 2, exactly
one line on stderr naming the offending key, no traceback, and no file written.

The run is seeded (``derandomize``) so it is reproducible, keeps no example database, and
calls :func:`tetherlab.cli.main` in this process (nothing is solved: every case is refused
before that).
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tetherlab import cli, solvers
from tetherlab.resources import scenario_path, shipped_scenarios
from tetherlab.scenario import _CABLE_KEYS, _ENV_KEYS, _LOWER_KEYS, _SIM_KEYS, _TOP_KEYS, _WINCH_KEYS, _read_with_base

N_SCENARIO_CASES = 300
N_OPTION_CASES = 120

#: the schema of the keys mutated: (table, key) -> kind
NUMBER_KEYS: dict[tuple[str, str], str] = {
    ("cable", "length"): "positive", ("cable", "diameter"): "positive", ("cable", "mass_per_length"): "positive",
    ("cable", "young_modulus"): "positive", ("cable", "drag_normal"): "nonnegative",
    ("cable", "drag_tangential"): "nonnegative", ("cable", "added_mass"): "nonnegative",
    ("cable", "axial_stiffness"): "positive", ("cable", "bending_stiffness"): "nonnegative",
    ("cable", "torsional_stiffness"): "nonnegative", ("cable", "poisson_ratio"): "poisson",
    ("environment", "water_depth"): "positive", ("environment", "water_density"): "positive",
    ("environment", "air_density"): "nonnegative", ("environment", "gravity"): "nonnegative",
    ("simulation", "duration"): "nonnegative", ("simulation", "dt"): "positive",
    ("simulation", "segments"): "integer", ("simulation", "output_points"): "integer",
}
CHOICE_KEYS: dict[tuple[str, str], tuple[str, ...]] = {
    ("cable", "tangential_drag_reference"): ("pi_d", "d"), ("cable", "drag_law"): ("crossflow", "componentwise"),
    ("winch", "bending"): ("clamped", "pinned"), ("winch", "torsion"): ("fixed", "swivel"),
}
SECTIONS = ("cable", "environment", "winch", "lower_end", "simulation")
ALLOWED = {"": _TOP_KEYS | {"base"}, "cable": _CABLE_KEYS, "environment": _ENV_KEYS, "winch": _WINCH_KEYS,
           "lower_end": _LOWER_KEYS, "simulation": _SIM_KEYS}
REQUIRED = {"cable": ("length", "diameter", "mass_per_length", "young_modulus"), "simulation": ("duration", "dt")}
#: the shipped scenarios, merged (base resolved), loaded once
BASES = {name: _read_with_base(scenario_path(name), ()) for name in shipped_scenarios()}

identifiers = st.from_regex(r"[a-z][a-z0-9_]{2,14}", fullmatch=True)


# ---------------------------------------------------------------------------------------
# a small TOML writer (tomllib reads only)
# ---------------------------------------------------------------------------------------


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):  # TOML wants DEL escaped too
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def to_toml(data: dict[str, Any], prefix: str = "") -> str:
    """TOML text of nested dicts (sub-tables as ``[a.b]`` headers, scalars first)."""
    lines = [f"{json.dumps(k)} = {_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in data.items():
        if isinstance(v, dict):
            name = f"{prefix}.{json.dumps(k)}" if prefix else json.dumps(k)
            out += f"\n[{name}]\n" + to_toml(v, name)
    return out


# ---------------------------------------------------------------------------------------
# one malformed case: (file bytes, extra argv, the key the message must name)
# ---------------------------------------------------------------------------------------

not_a_number = st.one_of(st.text(max_size=8), st.booleans(), st.lists(st.integers(), max_size=3),
                         st.dictionaries(identifiers, st.integers(), max_size=2))
non_finite = st.sampled_from([math.nan, math.inf, -math.inf])


def _bad_number(kind: str) -> st.SearchStrategy[Any]:
    bad = {
        "positive": st.one_of(st.just(0.0), st.floats(max_value=-1e-12, allow_nan=False, allow_infinity=False)),
        "nonnegative": st.floats(max_value=-1e-12, allow_nan=False, allow_infinity=False),
        "poisson": st.one_of(st.floats(min_value=0.5000001, max_value=1e9), st.floats(max_value=-1.0, min_value=-1e9)),
        "integer": st.one_of(st.integers(max_value=1), st.floats(min_value=2.5, max_value=1e3).filter(lambda x: x != int(x))),
    }[kind]
    return st.one_of(bad, not_a_number, non_finite)


@st.composite
def malformed_scenario(draw: st.DrawFn) -> tuple[bytes, str]:
    data = copy.deepcopy(BASES[draw(st.sampled_from(sorted(BASES)))])
    kind = draw(st.sampled_from(["unknown_key", "number", "choice", "vector", "name", "grid", "structure", "encoding"]))
    if kind == "unknown_key":
        table = draw(st.sampled_from(("",) + SECTIONS))
        key = draw(identifiers.filter(lambda k: k not in ALLOWED[table]))
        (data[table] if table else data)[key] = draw(st.one_of(st.integers(), st.text(max_size=5)))
        return to_toml(data).encode(), f"[{table}] {key}" if table else key
    if kind == "number":
        table, key = draw(st.sampled_from(sorted(NUMBER_KEYS)))
        data[table][key] = draw(_bad_number(NUMBER_KEYS[(table, key)]))
        return to_toml(data).encode(), f"[{table}] {key}"
    if kind == "choice":
        (table, key), allowed = draw(st.sampled_from(sorted(CHOICE_KEYS.items())))
        data[table][key] = draw(st.one_of(st.text(max_size=10).filter(lambda s: s not in allowed), st.integers(), st.booleans()))
        return to_toml(data).encode(), f"[{table}] {key}"
    if kind == "vector":
        table = draw(st.sampled_from(["winch"] + (["lower_end"] if "position" in data["lower_end"] else [])))
        data[table]["position"] = draw(st.one_of(
            st.lists(st.floats(-10, 10), min_size=0, max_size=2), st.lists(st.floats(-10, 10), min_size=4, max_size=6),
            st.lists(st.text(max_size=3), min_size=3, max_size=3), st.lists(non_finite, min_size=3, max_size=3), not_a_number))
        return to_toml(data).encode(), f"[{table}] position"
    if kind == "name":
        data["name"] = draw(st.one_of(
            st.text(min_size=1, max_size=12).map(lambda s: "../" + s), st.text(max_size=12).map(lambda s: "/" + s),
            st.text(max_size=8).map(lambda s: "." + s), st.sampled_from(["", "..", "a/b", "a b", "x" * 101, "é"]),
            st.integers(), st.booleans()))
        return to_toml(data).encode(), "name"
    if kind == "grid":
        sim = data["simulation"]
        dt, duration = float(sim["dt"]), float(sim["duration"])
        which = draw(st.sampled_from(["interval_off_grid", "interval_too_long", "prerun_off_grid", "dt_too_long"]))
        if which == "interval_off_grid":
            sim["output_interval"] = dt * (draw(st.integers(1, 5)) + draw(st.sampled_from([0.3, 0.5, 0.77])))
            return to_toml(data).encode(), "output_interval"
        if which == "interval_too_long":
            sim["output_interval"] = dt * (math.ceil(duration / dt) + draw(st.integers(1, 50)))
            return to_toml(data).encode(), "output_interval"
        if which == "prerun_off_grid":
            sim["prerun"] = dt * (draw(st.integers(0, 10)) + 0.5)
            return to_toml(data).encode(), "prerun"
        sim["dt"] = duration * draw(st.floats(1.01, 100.0))
        return to_toml(data).encode(), "dt"
    if kind == "structure":
        which = draw(st.sampled_from(["scalar_table", "array_of_tables", "drop_section", "drop_key", "methods_table",
                                      "methods_scalar"]))
        if which in ("scalar_table", "array_of_tables"):
            section = draw(st.sampled_from(SECTIONS))
            data[section] = draw(not_a_number.filter(lambda v: not isinstance(v, dict))) if which == "scalar_table" \
                else [data[section], data[section]]
            return to_toml(data).encode(), section
        if which == "drop_section":
            section = draw(st.sampled_from(SECTIONS))
            del data[section]
            return to_toml(data).encode(), f"[{section}]"
        if which == "drop_key":
            section = draw(st.sampled_from(sorted(REQUIRED)))
            key = draw(st.sampled_from(REQUIRED[section]))
            data[section].pop(key, None)
            return to_toml(data).encode(), f"[{section}] {key}"
        name = draw(identifiers.filter(lambda k: k not in solvers.METHODS))
        data["methods"] = {name: {"x": 1}} if which == "methods_table" else {draw(st.sampled_from(sorted(solvers.METHODS))): 3}
        return to_toml(data).encode(), f"[methods.{name}]" if which == "methods_table" else "[methods."
    # encodings: the valid text made unreadable
    text = to_toml(data)
    which = draw(st.sampled_from(["utf16", "latin1", "stray_byte", "nul"]))
    if which == "utf16":
        return text.encode(draw(st.sampled_from(["utf-16", "utf-16-le", "utf-32"]))), "file"
    if which == "latin1":
        data["description"] = "caf" + draw(st.text(alphabet="éèàüßñø", min_size=1, max_size=5))
        return to_toml(data).encode("latin-1", errors="replace"), "file"
    raw = text.encode()
    pos = draw(st.integers(0, len(raw)))
    junk = draw(st.sampled_from([b"\xff", b"\xfe\xfe", b"\xc3(", b"\x80"])) if which == "stray_byte" else b"\x00"
    return raw[:pos] + junk + raw[pos:], "file"


@st.composite
def malformed_options(draw: st.DrawFn) -> tuple[list[str], str]:
    """(the command-line arguments after the scenario, the key the message must name)."""
    method = draw(st.sampled_from(sorted(solvers.METHODS)))
    kind = draw(st.sampled_from(["bad_json", "not_object", "unknown", "wrong_type", "method", "variant"]))
    if kind == "method":
        name = draw(st.one_of(identifiers, st.text(min_size=1, max_size=10)).filter(lambda m: m.strip() not in solvers.METHODS))
        return [f"--method={name}"], "--method"
    if kind == "variant":
        name = draw(st.text(min_size=1, max_size=12).filter(lambda v: v not in solvers.variants(method)))
        return ["--method", method, f"--variant={name}"], "--variant"
    text, key = _bad_options(draw, method, kind)
    return ["--method", method, f"--options={text}"], key


def _bad_options(draw: st.DrawFn, method: str, kind: str) -> tuple[str, str]:
    """(an --options string, the key the message must name)."""
    if kind == "bad_json":
        text = draw(st.one_of(st.text(min_size=1, max_size=20), st.just("{bad json"), st.just("{'a': 1}"),
                              st.just('{"a": }'), st.just("{,}")))
        try:
            json.loads(text)
            text = "{" + text  # valid JSON by chance: break it
        except ValueError:
            pass
        return text, "--options"
    if kind == "not_object":
        value = draw(st.one_of(st.lists(st.integers(), max_size=3), st.integers(), st.text(max_size=5), st.none(),
                               st.booleans(), st.floats(allow_nan=False, allow_infinity=False)))
        return json.dumps(value), "--options"
    spec = getattr(solvers.load_method(method), "METHOD", None)
    declared = spec.options if isinstance(spec, solvers.MethodSpec) else ()
    if kind == "wrong_type" and declared:
        opt = draw(st.sampled_from(declared))
        wrong = {bool: st.one_of(st.integers(), st.text(max_size=4)), int: st.one_of(st.text(max_size=4), st.lists(st.integers())),
                 float: st.one_of(st.text(max_size=4), st.booleans(), st.lists(st.integers())),
                 str: st.one_of(st.integers(), st.booleans(), st.lists(st.integers()))}[opt.type]
        return json.dumps({opt.name: draw(wrong)}), opt.name
    names = {o.name for o in declared}
    key = draw(identifiers.filter(lambda k: k not in names)) + "_nosuch"
    return json.dumps({key: draw(st.one_of(st.integers(), st.text(max_size=4)))}), key


# ---------------------------------------------------------------------------------------
# the property
# ---------------------------------------------------------------------------------------


def refused(argv: list[str], key: str, folder: Path) -> None:
    """``tetherlab argv`` run in ``folder`` gives 2, one stderr line naming ``key``, no file."""
    err = io.StringIO()
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                code = cli.main(argv)
            except SystemExit as exc:
                code = exc.code
    finally:
        os.chdir(cwd)
    text = err.getvalue()
    assert code == 2, (argv, text)
    assert "Traceback" not in text, text
    lines = text.strip().splitlines()
    assert len(lines) == 1, lines
    assert key in lines[0], (key, lines[0])
    assert sorted(p.name for p in folder.iterdir()) == ["case.toml"], list(folder.iterdir())


FUZZ = settings(derandomize=True, database=None, deadline=None, print_blob=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


def test_fuzz_malformed_scenarios(capsys):
    seen: list[str] = []

    @settings(FUZZ, max_examples=N_SCENARIO_CASES)
    @given(malformed_scenario(), st.sampled_from(sorted(solvers.METHODS)))
    def check(case: tuple[bytes, str], method: str) -> None:
        content, key = case
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "case.toml"
            path.write_bytes(content)
            refused(["run", str(path), "--method", method, "-q"], key, Path(tmp))
        seen.append(key)

    check()
    with capsys.disabled():
        print(f"\nfuzz: {len(seen)} malformed scenarios refused (exit 2, one line, key named, nothing written)")
    assert len(seen) >= N_SCENARIO_CASES


def test_fuzz_malformed_options(capsys):
    seen: list[str] = []
    valid = to_toml(BASES["catenary_two_media"]).encode()

    @settings(FUZZ, max_examples=N_OPTION_CASES)
    @given(malformed_options())
    def check(case: tuple[list[str], str]) -> None:
        args, key = case
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "case.toml"
            path.write_bytes(valid)
            refused(["run", str(path), *args, "-q"], key, Path(tmp))
        seen.append(key)

    check()
    with capsys.disabled():
        print(f"\nfuzz: {len(seen)} malformed --options, --method and --variant values refused")
    assert len(seen) >= N_OPTION_CASES


def test_toml_writer_round_trips_every_shipped_scenario():
    import tomllib

    for name, data in BASES.items():
        assert tomllib.loads(to_toml(data)) == data, name


@pytest.mark.parametrize("name", sorted(BASES))
def test_unmutated_scenarios_are_valid(name, tmp_path):
    """The fuzz's starting points load: every refusal above comes from the mutation."""
    from tetherlab.scenario import load_scenario

    path = tmp_path / "case.toml"
    path.write_text(to_toml(BASES[name]), encoding="utf-8")
    load_scenario(path)
