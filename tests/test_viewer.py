"""The rerun recording in the real viewer: ``rerun --headless`` driven by
``rerun.experimental.ViewerClient`` (needs a Vulkan driver; Debian: ``mesa-vulkan-drivers``).

Each check compares two screenshots of the same view that differ in one thing, set through the
viewer's blueprint (``set_blueprint`` with a changed entity query), so that it measures the
thing itself and not the rest of the scene:

* a per-method 3D view with and without its cable: the cable changes enough pixels (non-blank);
* the overlay with the labels hidden: every method's own colour is present, the colours are
  distinct;
* the overlay with and without the water surface: the water hides almost none of the cable's
  pixels (a solid sheet would hide the submerged part, most of it).

The tests skip, with the viewer's own error, only when the headless viewer cannot start.
The quick test runs in the default test run (≈ 15 s); the one on ``compare`` of
``paper_acceleration`` (screenshots at t = 0 and 50 s in ``logs/paper_acceleration/``) is
also marked ``slow``: it runs the compare unless its outputs are already in ``logs/``.
"""

from __future__ import annotations

import io
import shutil
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from tetherlab.rerun_log import entity_label, method_color, method_title, write_recording
from tetherlab.scenario import load_scenario

pytestmark = pytest.mark.viewer

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "comparisons" / "scenarios"
#: a pixel "has" a method colour when its RGB distance to it is below this (lines are flat-shaded
#: and antialiased; the nearest other colour — water grid, floor, another method — is ≥ 70 away)
COLOR_DIST = 35.0
#: a per-method view is non-blank when its cable changes at least this many pixels
MIN_CABLE_PIXELS = 400
#: each method's colour covers at least this many pixels of the overlay (cables 0.3 m apart)
MIN_METHOD_PIXELS = 150
#: each method's colour covers at least this many overlay pixels when its label is counted too
MIN_LABEL_PIXELS = 40
#: share of the cable's pixels still visible with the water surface drawn
WATER_VISIBLE_SHARE = 0.9
#: elevation of the eye for the water check, degrees (the surface then hides most of a solid sheet's
#: submerged cable: 3 % visible in a check with the old opaque Mesh3D sheet, 96 % with the line grid)
STEEP_ELEVATION = 55.0
#: channels (0–255) by which a pixel must change to count as changed
CHANGE = 30


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _probe_recording(path: Path) -> Path:
    """Two points in a recording of their own: what any working viewer can draw."""
    import rerun as rr

    rec = rr.RecordingStream("tetherlab_viewer_probe")
    rec.save(str(path))
    rec.set_time("sim_time", duration=0.0)
    rec.log("probe", rr.Points3D([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]))
    rec.flush()
    rec.disconnect()
    return path


@pytest.fixture(scope="module")
def viewer(tmp_path_factory: pytest.TempPathFactory) -> Iterator[object]:
    """A headless rerun viewer; skips with the reason when it cannot start or cannot render.

    Without a Vulkan driver the viewer falls back to a GL software rasterizer and panics at its
    first frame ("Failed to get render context"), which may come after it has answered a first
    request: so it must render a probe recording of its own (two points, not ours) before the
    tests use it. A failure on our recordings after that is the tests' to report.
    """
    if shutil.which("rerun") is None:
        pytest.skip("the rerun CLI (installed with rerun-sdk) is not on PATH")
    import rerun.experimental as rx

    hint = "no Vulkan adapter? Debian: apt-get install mesa-vulkan-drivers (.ci/run does)"
    try:
        client = rx.ViewerClient.spawn(headless=True, port=_free_port(), hide_welcome_screen=True)
    except Exception as exc:  # noqa: BLE001 - cannot start: skip with its reason
        pytest.skip(f"the headless rerun viewer cannot start ({hint}): {type(exc).__name__}: {exc}")
    try:
        views = _open(client, _probe_recording(tmp_path_factory.mktemp("probe") / "probe.rrd"), 0.0)
        for _ in range(20):  # the first blueprint may still be replaced (view ids change): retry
            try:
                client.take_screenshot(next(iter(views.values())))
                break
            except Exception:  # noqa: BLE001 - retried; a dead viewer fails get_state below
                time.sleep(0.25)
                views = {v.name: v.view_id for v in client.get_state().views} or views
        client.close("all")
    except Exception as exc:  # noqa: BLE001
        try:
            client.quit()
        except Exception:  # noqa: BLE001 - it has died already
            pass
        pytest.skip(f"the headless rerun viewer cannot render a probe recording ({hint}): {type(exc).__name__}: {exc}")
    try:
        yield client
    finally:
        client.quit()


def _open(client, path: Path, t: float) -> dict[str, str]:  # type: ignore[no-untyped-def]
    """Open a recording at time t (paused); returns view name → view id."""
    client.close("all") if client.get_state().recordings else None
    client.open(str(path))
    client.set_time("sim_time", duration=t, play_state="paused")
    for _ in range(50):
        views = {v.name: v.view_id for v in client.get_state().views}
        if views:
            return views
        time.sleep(0.2)
    raise AssertionError("the viewer shows no views for the recording")


def _shot(client, view_id: str | None = None) -> np.ndarray:  # type: ignore[no-untyped-def]
    from PIL import Image

    png = client.take_screenshot(view_id)
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def _set_query(client, view_id: str, query: list[str]) -> list[str]:  # type: ignore[no-untyped-def]
    """Replace one view's entity query in the viewer; returns the previous query."""
    bp = client.get_blueprint()
    d = bp.blueprint
    key = f"/view/{view_id}/ViewContents"
    old = list(d[key]["ViewContents"]["query"])
    d[key]["ViewContents"]["query"] = query
    client.set_blueprint(d, store_id=bp.store_id)
    return old


def _near(img: np.ndarray, rgb: tuple[int, int, int]) -> np.ndarray:
    return np.linalg.norm(img - np.array(rgb), axis=2) < COLOR_DIST


def _changed(a: np.ndarray, b: np.ndarray) -> int:
    return int(np.sum(np.max(np.abs(a - b), axis=2) > CHANGE))


def check_method_views(client, views: dict[str, str], results, labels) -> dict[str, float]:  # type: ignore[no-untyped-def]
    """Each method's 3D view is non-blank: its cable changes pixels; returns the counts."""
    measured: dict[str, float] = {}
    for r, lab in zip(results, labels):
        vid = views[f"{method_title(r)}: colour = T [N]"]
        with_cable = _shot(client, vid)
        old = _set_query(client, vid, [q for q in _query(client, vid) if not q.startswith("+ /cable/")])
        without = _shot(client, vid)
        _set_query(client, vid, old)
        n = _changed(with_cable, without)
        measured[f"cable pixels {lab}"] = n
        assert n >= MIN_CABLE_PIXELS, f"{method_title(r)}: the 3D view is blank ({n} pixels from the cable)"
    return measured


def check_overlay(client, views: dict[str, str], results, labels, colors, *, hide_labels: bool,  # type: ignore[no-untyped-def]
                  min_method_pixels: int = MIN_METHOD_PIXELS) -> dict[str, float]:
    """The overlay shows one distinct colour per method (on the cables alone with
    ``hide_labels``, else on cables and labels), and the water does not cover the submerged
    cable; returns what was measured."""
    measured: dict[str, float] = {}
    vid = views["all methods: colour = method"]
    full = _query(client, vid)
    cables = full + [f"- /cable/{lab}/{part}" for lab in labels for part in ("label", "leader", "lower_end")]
    _set_query(client, vid, cables if hide_labels else full)
    overlay = _shot(client, vid)
    for k, (r, c) in enumerate(zip(results, colors)):
        n = int(np.sum(_near(overlay, c)))
        measured[f"overlay pixels {labels[k]}"] = n
        assert n >= min_method_pixels, f"{method_title(r)}: its colour rgb{c} covers only {n} overlay pixels"
    dists = [np.linalg.norm(np.subtract(a, b)) for i, a in enumerate(colors) for b in colors[i + 1:]]
    assert min(dists) > 2 * COLOR_DIST, "two methods share a colour"
    # the water does not cover the submerged cable: seen from steeply above (so that the water
    # surface lies in front of the submerged part), cables only, with and without the water
    _set_query(client, vid, cables)
    eye = _set_eye_elevation(client, vid, STEEP_ELEVATION)
    wet = _shot(client, vid)
    _set_query(client, vid, cables + ["- /environment/water_surface"])
    dry = _shot(client, vid)
    wet_px = np.any([_near(wet, c) for c in colors], axis=0)
    dry_px = np.any([_near(dry, c) for c in colors], axis=0)
    share = float(np.sum(wet_px & dry_px) / max(int(np.sum(dry_px)), 1))
    measured["cable visible with water"] = share
    assert np.sum(dry_px) > MIN_CABLE_PIXELS
    assert share >= WATER_VISIBLE_SHARE, f"the water surface hides {1 - share:.0%} of the cable"
    _set_eye(client, vid, eye)
    _set_query(client, vid, full)
    return measured


def _set_eye(client, view_id: str, eye: dict) -> None:  # type: ignore[no-untyped-def]
    bp = client.get_blueprint()
    bp.blueprint[f"/view/{view_id}/EyeControls3D"]["EyeControls3D"] = eye
    client.set_blueprint(bp.blueprint, store_id=bp.store_id)


def _set_eye_elevation(client, view_id: str, degrees: float) -> dict:  # type: ignore[no-untyped-def]
    """Move a 3D view's eye to ``degrees`` above its look target (same distance and azimuth);
    returns the previous eye controls."""
    old = dict(client.get_blueprint().blueprint[f"/view/{view_id}/EyeControls3D"]["EyeControls3D"])
    target, pos = np.array(old["look_target"], float), np.array(old["position"], float)
    v = pos - target
    h = np.array([v[0], v[1], 0.0])
    el = np.radians(degrees)
    new = target + np.linalg.norm(v) * (np.cos(el) * h / np.linalg.norm(h) + np.sin(el) * np.array([0.0, 0.0, 1.0]))
    _set_eye(client, view_id, {**old, "position": new.tolist()})
    return old


def _query(client, view_id: str) -> list[str]:  # type: ignore[no-untyped-def]
    return list(client.get_blueprint().blueprint[f"/view/{view_id}/ViewContents"]["ViewContents"]["query"])


def test_viewer_shows_each_method_distinct_colours_and_the_cable_through_the_water(viewer, tmp_path):
    from test_rerun import standin_comparison

    sc = load_scenario(SCENARIOS / "catenary_two_media.toml")
    results = standin_comparison(sc)
    path = write_recording(results, sc, tmp_path / "cmp.rrd")
    views = _open(viewer, path, 5.0)
    assert viewer.get_state().recordings[0].current_time == 5_000_000_000
    labels = [entity_label(r.method) for r in results]
    check_method_views(viewer, views, results, labels)
    check_overlay(viewer, views, results, labels, [method_color(k) for k in range(len(results))], hide_labels=True)


def _recorded_colors(rrd: Path) -> dict[str, tuple[int, int, int]]:
    """Method label → RGB of its lower-end marker, as stored in the recording (its plain colour)."""
    from rerun.chunk import RrdReader

    out = {}
    for ch in RrdReader(str(rrd)).store().stream().to_chunks():
        parts = ch.entity_path.strip("/").split("/")
        if ch.is_static and len(parts) == 3 and parts[0] == "cable" and parts[2] == "lower_end":
            (packed,) = ch.to_record_batch().column("Points3D:colors").to_pylist()[0]
            out[parts[1]] = ((packed >> 24) & 255, (packed >> 16) & 255, (packed >> 8) & 255)
    return out


@pytest.mark.slow
def test_compare_paper_acceleration_screenshots(viewer):
    """``compare`` on paper case A in the viewer at t = 0 and 50 s; screenshots to
    ``logs/paper_acceleration/viewer_t0.png`` … (whole viewer and the overlay view). An existing
    compare output in logs/ is reused (the compare takes minutes)."""
    from PIL import Image

    from tetherlab import cli
    from tetherlab.result import load_result

    out = ROOT / "logs" / "paper_acceleration"
    rrd = out / "comparison.rrd"
    if not rrd.is_file():
        assert cli.main(["compare", str(SCENARIOS / "paper_acceleration.toml"), "--out", str(out), "-q"]) == 0
    by_label = {entity_label(r.method): r for r in (load_result(p) for p in (out / "results").glob("*.npz"))}
    colors = _recorded_colors(rrd)
    assert len(colors) >= 4 and set(colors) <= set(by_label)
    labels = list(colors)
    results = [by_label[lab] for lab in labels]
    assert len(set(colors.values())) == len(labels), "two methods share a colour in the recording"
    for t, tag in ((0.0, "t0"), (50.0, "t50")):
        views = _open(viewer, rrd, t)
        # the like-for-like cables lie within millimetres of each other: the labels tell them apart
        measured = check_overlay(viewer, views, results, labels, [colors[lab] for lab in labels], hide_labels=False,
                                 min_method_pixels=MIN_LABEL_PIXELS)
        measured |= check_method_views(viewer, views, results, labels)
        (out / f"viewer_{tag}.txt").write_text("".join(f"{k}: {v}\n" for k, v in measured.items()))
        Image.fromarray(_shot(viewer).astype(np.uint8)).save(out / f"viewer_{tag}.png")
        Image.fromarray(_shot(viewer, views["all methods: colour = method"]).astype(np.uint8)).save(out / f"viewer_overlay_{tag}.png")
