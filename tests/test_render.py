"""tetherlab.presentation: the off-screen MuJoCo render (``tetherlab render``) and ``tetherlab view``.

The video test decodes the written mp4 and checks, frame by frame, that the pixels along the
cable's projected path (vertex positions projected with each frame's own OpenGL camera)
differ from the background beside the path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tetherlab import presentation
from tetherlab.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios"
#: a path pixel "shows the cable" when a channel differs by more than this (0–255) from both
#: background samples beside the path (H.264 at quality 8 keeps a 6 px orange tube well above it)
PIXEL_CONTRAST = 40
#: background samples are taken this far from the path, px, on both sides
SIDE_OFFSET = 14
#: the cable must show this far (px) to both sides of its projected centre line
CABLE_HALF_WIDTH = 2.0
#: share of path samples that must show the cable (the ends may sit on the winch or the ROV)
PATH_SHARE = 0.8


def _path_samples(frame: presentation.Frame, per_segment: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Points along the projected cable (n, 2) (col, row) and unit normals to the path (n, 2)."""
    uv = frame.project(frame.vertices)
    pts, nrm = [], []
    for a, b in zip(uv[:-1], uv[1:]):
        d = b - a
        if not np.all(np.isfinite(d)) or np.linalg.norm(d) < 1e-9:
            continue
        n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
        for w in (np.arange(per_segment) + 0.5) / per_segment:
            pts.append(a + w * d)
            nrm.append(n)
    return np.array(pts), np.array(nrm)


def _share_on_cable(image: np.ndarray, frame: presentation.Frame, across: float = 0.0) -> float:
    """Share of path samples whose pixels (on the path, and ``across`` px to both sides of it)
    all differ from both background samples beside the path."""
    h, w = image.shape[:2]
    pts, nrm = _path_samples(frame)
    img = image.astype(int)
    hits = total = 0
    for p, n in zip(pts, nrm):
        s1 = np.round(p + SIDE_OFFSET * n).astype(int)
        s2 = np.round(p - SIDE_OFFSET * n).astype(int)
        ons = [np.round(p + a * n).astype(int) for a in ((0.0,) if across == 0 else (-across, 0.0, across))]
        if not all(0 <= q[0] < w and 0 <= q[1] < h for q in (*ons, s1, s2)):
            continue
        total += 1
        hits += int(all(np.max(np.abs(img[c[1], c[0]] - img[s[1], s[0]])) > PIXEL_CONTRAST for c in ons for s in (s1, s2)))
    assert total > 50, f"only {total} path samples inside the image: the camera does not frame the cable"
    return hits / total


def test_render_cli_writes_an_mp4_showing_the_cable(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    import imageio.v2 as imageio

    from tetherlab import cli

    frames: list[presentation.Frame] = []
    original = presentation.render_frames

    def recording(*args, **kwargs):  # type: ignore[no-untyped-def]
        for f in original(*args, **kwargs):
            frames.append(f)
            yield f

    monkeypatch.setattr(presentation, "render_frames", recording)
    out = tmp_path / "scene.mp4"
    status = cli.main(["render", str(SCENARIOS / "paper_acceleration.toml"), "--out", str(out),
                       "--duration", "1.0", "--fps", "4"])
    assert status == 0, capsys.readouterr().err
    assert f"wrote {out}" in capsys.readouterr().out
    assert out.is_file() and out.stat().st_size > 10_000 and not list(tmp_path.glob("*.tmp*"))
    video = imageio.mimread(out, memtest=False)
    assert len(video) == len(frames) == 5                      # t = 0, 0.25, …, 1 s
    for img, f in zip(video, frames):
        assert img.shape == (presentation.HEIGHT, presentation.WIDTH, 3) == (720, 1280, 3)
        share = _share_on_cable(np.asarray(img), f)
        assert share >= PATH_SHARE, f"t = {f.time:.2f} s: only {share:.0%} of the cable's path differs from the background"
        # and the cable is a few pixels wide, not MuJoCo's sub-pixel 28 mm flex alone
        wide = _share_on_cable(np.asarray(img), f, across=CABLE_HALF_WIDTH)
        assert wide >= PATH_SHARE, f"t = {f.time:.2f} s: the cable is thinner than {2 * CABLE_HALF_WIDTH + 1:.0f} px ({wide:.0%})"
    # the camera frames the cable: its projected extent fills most of the frame's width or height
    uv = frames[-1].project(frames[-1].vertices)
    span = np.nanmax(uv, axis=0) - np.nanmin(uv, axis=0)
    assert max(span[0] / 1280, span[1] / 720) > 0.6, span


def test_render_png_sequence_for_a_folder(tmp_path: Path) -> None:
    import matplotlib.image as mpimg

    sc = load_scenario(SCENARIOS / "catenary_air.toml")
    out = presentation.render_to(sc, tmp_path / "frames", duration=0.0, width=640, height=368)
    pngs = sorted(out.glob("*.png"))
    assert [p.name for p in pngs] == ["frame_00000.png"]
    img = mpimg.imread(pngs[0])
    assert img.shape[:2] == (368, 640)
    assert float(np.std(img[..., :3])) > 0.01          # not a blank frame


def test_view_without_display_exits_1(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)

    class Args:
        scenario = str(SCENARIOS / "paper_acceleration.toml")

    assert presentation.view_cli(Args()) == 1
    assert "no display" in capsys.readouterr().err


def test_solver_module_holds_no_presentation() -> None:
    from tetherlab.solvers.mujoco import method as mujoco_scene

    for name in ("render_frames", "render_to", "render_cli", "view_cli"):
        assert not hasattr(mujoco_scene, name), name
