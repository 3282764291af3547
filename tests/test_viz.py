"""Tests for i2f_tutorial.viz: self-contained animation pages, ghosts, server cleanup, plots.

The recorded key frames are decoded from the page (base64 msgpack commands, as the
meshcat viewer reads them) and compared with Pinocchio's geometry placements.
"""
from __future__ import annotations

import base64
import html as htmllib
import os
import re
from pathlib import Path
from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pinocchio as pin
import pytest
import umsgpack

from i2f_tutorial import robots, viz

RATE = 100.0  # Hz
FPS = 10.0  # -> one frame every 10 samples
T = 101  # 1 s of samples -> frames at samples 0, 10, ..., 100


def decode_commands(page: str) -> list[dict]:
    """The meshcat commands embedded in a static page, in order."""
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", page)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def animation_clips(page: str) -> dict[str, dict]:
    anims = [c for c in decode_commands(page) if c["type"] == "set_animation"]
    assert len(anims) == 1, "expected exactly one set_animation command"
    return {a["path"]: a["clip"] for a in anims[0]["animations"]}


def child_pids() -> set[int]:
    """Live (non-zombie) child processes of this test process, from /proc."""
    me, out = os.getpid(), set()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == me and fields[0] != "Z":
            out.add(int(d.name))
    return out


@pytest.fixture(scope="module")
def robot():
    return robots.load("panda", dof=3)


@pytest.fixture(scope="module")
def traj(robot):
    t = np.arange(T) / RATE
    q = robot.q_home + 0.4 * np.sin(2 * np.pi * t[:, None] * np.array([1.0, 0.5, 0.7]))
    return q


@pytest.fixture(scope="module")
def page(robot, traj):
    before = child_pids()
    out = viz.animate(
        robot, traj, RATE, fps=FPS, mesh="collision", ghosts={"GIP model": traj[::-1], "SE": traj * 0.9}
    )
    assert child_pids() <= before, "animate left a meshcat server process behind"
    return out


def test_page_is_self_contained(page):
    assert page.lstrip().lower().startswith("<!doctype html>")
    assert "new MeshCat.Viewer" in page
    assert not re.search(r"<script[^>]*\bsrc\s*=", page, re.I), "external script"
    assert not re.search(r"<link[^>]*\bhref\s*=\s*[\"']?(https?:)?//", page, re.I), "external stylesheet"
    assert not re.search(r"(src|href)\s*=\s*[\"']?https?://", page, re.I)
    assert not re.search(r"fetch\(\s*[\"']https?://", page)
    assert 0.9 < viz.size_mb(page) < 3.0  # viewer ~0.85 MB + collision meshes


def test_frame_count_and_rate(page):
    clips = animation_clips(page)
    expected_frames = len(range(0, T, int(RATE / FPS)))  # 11
    for clip in clips.values():
        assert clip["fps"] == pytest.approx(FPS)
        for track in clip["tracks"]:
            assert len(track["keys"]) == expected_frames
            assert [k["time"] for k in track["keys"]] == list(range(expected_frames))


def test_keyframes_match_pinocchio_placements(robot, traj, page):
    clips = animation_clips(page)
    gm = robot.collision_model
    gd = gm.createData()
    data = robot.model.createData()
    step = int(RATE / FPS)
    checked = 0
    for name, q_src in (("panda-3dof", traj), ("ghosts/GIP_model", traj[::-1])):
        for obj in gm.geometryObjects:
            clip = clips[f"/meshcat/{name}/visuals/{obj.name}"]
            pos = {t["name"]: t["keys"] for t in clip["tracks"]}[".position"]
            for k in (0, 4, 10):
                pin.updateGeometryPlacements(robot.model, data, gm, gd, q_src[k * step])
                expected = gd.oMg[gm.getGeometryId(obj.name)].translation
                np.testing.assert_allclose(pos[k]["value"], expected, atol=1e-12)
                checked += 1
    assert checked == 2 * 3 * len(gm.geometryObjects)
    # the motion is really there: the last link moves between frames
    last = clips[f"/meshcat/panda-3dof/visuals/{gm.geometryObjects[3].name}"]
    keys = {t["name"]: t["keys"] for t in last["tracks"]}[".position"]
    assert np.linalg.norm(np.subtract(keys[0]["value"], keys[5]["value"])) > 1e-3


def test_ghosts_are_translucent_and_coloured(page, robot):
    objs = {c["path"]: c for c in decode_commands(page) if c["type"] == "set_object"}
    n_geom = len(robot.collision_model.geometryObjects)
    for label, rgb in (("GIP_model", viz.GHOST_COLORS[0]), ("SE", viz.GHOST_COLORS[1])):
        mine = [c for p, c in objs.items() if p.startswith(f"/meshcat/ghosts/{label}/visuals/")]
        assert len(mine) == n_geom
        colour = int(rgb[0] * 255) * 256**2 + int(rgb[1] * 255) * 256 + int(rgb[2] * 255)
        for c in mine:
            (mat,) = c["object"]["materials"]
            assert mat["transparent"] is True and mat["opacity"] == pytest.approx(0.35)
            assert mat["color"] == colour
    main = [c for p, c in objs.items() if p.startswith("/meshcat/panda-3dof/visuals/")]
    assert len(main) == n_geom
    assert all(not c["object"]["materials"][0]["transparent"] for c in main)


def test_visual_meshes_are_larger_and_scene_is_reset(robot, traj):
    with viz.meshcat_server() as vis:  # one server for both pages
        big = viz.animate(robot, traj[:3], RATE, mesh="visual", fps=FPS, visualizer=vis)
        small = viz.animate(
            robot, traj[:3], RATE, mesh="collision", fps=FPS, visualizer=vis, camera=([2.0, 0.5, 1.0], [0.0, 0.0, 0.5])
        )
    assert viz.size_mb(big) > 5 * viz.size_mb(small)
    assert viz.size_mb(small) < 3.0, "the visual meshes of the first page were not cleared"
    assert len(animation_clips(small)) == len(robot.collision_model.geometryObjects)
    assert len(animation_clips(big)) == len(robot.visual_model.geometryObjects)
    # camera: scene shifted by -target, camera at position - target in meshcat's y-up frame
    cmds = decode_commands(small)
    # (a reused server replays the first page's camera too; the last command wins)
    cam = [c for c in cmds if c["type"] == "set_property" and c["path"] == "/Cameras/default/rotated/<object>"][-1]
    assert cam["property"] == "position" and np.allclose(cam["value"], [2.0, 0.5, -0.5])
    (shift,) = [c for c in cmds if c["type"] == "set_transform" and c["path"] == "/meshcat"]
    np.testing.assert_allclose(np.reshape(shift["matrix"], (4, 4), order="F")[:3, 3], [0.0, 0.0, -0.5])


def test_server_shut_down_on_exception():
    before = child_pids()
    with pytest.raises(RuntimeError, match="boom"):
        with viz.meshcat_server() as vis:
            proc = vis.window.server_proc
            assert proc.pid in child_pids()
            raise RuntimeError("boom")
    assert proc.poll() is not None
    assert proc.pid not in child_pids()
    assert child_pids() <= before


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(q=np.zeros((5, 7))), r"q must have shape \(T, 3\)"),
        (dict(q=np.zeros((5, 3, 1))), r"q must have shape"),
        (dict(q=np.full((5, 3), np.nan)), r"q contains .* NaN"),
        (dict(ghosts={"a": np.zeros((4, 3))}), r"ghosts\['a'\] must have the shape of q, \(5, 3\)"),
        (dict(ghosts={"a": np.zeros((5, 2))}), r"ghosts\['a'\] must have shape \(T, 3\)"),
        (dict(ghosts={"a": np.full((5, 3), np.inf)}), r"ghosts\['a'\] contains"),
        (dict(ghosts={"a b": np.zeros((5, 3)), "a/b": np.zeros((5, 3))}), r"distinct"),
        (dict(mesh="stl"), r"mesh must be one of"),
        (dict(ghost_mesh="x"), r"ghost_mesh must be one of"),
        (dict(rate=0.0), r"rate must be a positive"),
        (dict(fps=np.nan), r"fps must be"),
        (dict(ghost_opacity=0.0), r"ghost_opacity"),
        (dict(ghosts={"a": np.zeros((5, 3))}, ghost_colors=[(2.0, 0, 0)]), r"ghost_colors\[0\]"),
        (dict(camera=([1.0, 1.0], [0.0, 0.0, 0.0])), r"camera must be \(position, target\)"),
    ],
)
def test_bad_inputs_raise_before_any_server(robot, kwargs, match):
    args = dict(q=np.zeros((5, 3)), rate=RATE)
    args.update(kwargs)
    before = child_pids()
    with pytest.raises(ValueError, match=match):
        viz.animate(robot, args.pop("q"), args.pop("rate"), **args)
    assert child_pids() <= before


def test_embed_roundtrips_the_page(page, tmp_path):
    obj = viz.embed(page, height=321)
    m = re.fullmatch(r'<div[^>]*><iframe srcdoc="([^"]*)" style="[^"]*height: 321px;[^"]*"[^>]*></iframe></div>', obj.data, re.S)
    assert m, obj.data[:200]
    assert htmllib.unescape(m.group(1)) == page
    path = viz.save_html(page, tmp_path / "sub" / "anim.html")
    assert path.read_text(encoding="utf-8") == page
    assert viz.size_mb(page) == pytest.approx(path.stat().st_size / 1e6)
    with pytest.raises(ValueError, match="HTML page"):
        viz.embed("not a page")
    with pytest.raises(ValueError, match="height"):
        viz.embed(page, height=0)


def _fake_dataset(rate=100.0, seconds=40.0, n=3, seed=0):
    t = np.arange(int(seconds * rate)) / rate
    freqs = np.array([0.3, 0.6, 2.0])[:n]
    q = np.sin(2 * np.pi * t[:, None] * freqs)
    qd = 2 * np.pi * freqs * np.cos(2 * np.pi * t[:, None] * freqs)
    qdd = -((2 * np.pi * freqs) ** 2) * q
    tau_true = 3.0 * q
    tau = tau_true + 0.01 * np.random.default_rng(seed).standard_normal(q.shape)
    return SimpleNamespace(q=q, qd=qd, qdd=qdd, tau=tau, tau_true=tau_true, rate=rate), freqs


def test_plot_trajectory_draws_every_signal():
    import matplotlib.pyplot as plt

    viz.set_style()
    ds, _ = _fake_dataset()
    fig = viz.plot_trajectory(ds, seconds=5.0, joints=[0, 2])
    axes = fig.axes
    assert len(axes) == 4
    for ax in axes[:3]:
        assert len(ax.lines) == 2
        assert len(ax.lines[0].get_xdata()) == 500
    np.testing.assert_allclose(axes[1].lines[1].get_ydata(), ds.qd[:500, 2])
    # torques: true lines, then the noisy measurements as dots
    np.testing.assert_allclose(axes[3].lines[0].get_ydata(), ds.tau_true[:500, 0])
    np.testing.assert_allclose(axes[3].lines[2].get_ydata(), ds.tau[:500, 0])
    assert axes[3].lines[2].get_linestyle() == "None"
    assert len(fig.legends) == 1
    with pytest.raises(ValueError, match="joints"):
        viz.plot_trajectory(ds, joints=[3])
    with pytest.raises(TypeError, match="missing"):
        viz.plot_trajectory(SimpleNamespace(q=ds.q, rate=100.0))
    plt.close("all")


def test_plot_spectrum_peaks_at_signal_frequency():
    import matplotlib.pyplot as plt

    ds, freqs = _fake_dataset()
    ax = viz.plot_spectrum(ds, signal="q", cutoff=1.0)
    for line, f0 in zip(ax.lines[:3], freqs):
        f, p = line.get_xdata(), line.get_ydata()
        assert abs(f[np.argmax(p)] - f0) < 0.05
    cut = ax.lines[3]
    assert np.allclose(cut.get_xdata(), 1.0)
    with pytest.raises(ValueError, match="signal must be one of"):
        viz.plot_spectrum(ds, signal="x")
    plt.close("all")
