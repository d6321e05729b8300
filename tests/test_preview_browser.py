"""Previews in a real browser: headless Chromium renders the static page and the live
viewer; the screenshots must show the scene's geometry.

Chromium is Debian's ``chromium`` package; the session fixture installs it when it is
missing (as root, with apt-get) and skips these tests only where it cannot be installed.
WebGL runs on SwiftShader (software), so no GPU is needed. Network access is cut off by
host-resolver rules: the static page must render with nothing but itself.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess

import numpy as np
import pytest
from PIL import Image

from planning import preview as pv
from worldmodel.model import WorldModel
from worldmodel.primitives import Cylinder, Plane

pytestmark = pytest.mark.browser

INSTALL_TIMEOUT = 900
RENDER_TIMEOUT = 120
ORANGE = pv.TYPE_COLORS["cylinder"]


@pytest.fixture(scope="session")
def chromium() -> str:
    exe = shutil.which("chromium") or (os.path.exists("/usr/bin/chromium") and "/usr/bin/chromium") or None
    if exe:
        return exe
    if os.geteuid() != 0 or not shutil.which("apt-get"):
        pytest.skip("chromium is not installed and apt-get cannot run here (not root)")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    try:
        subprocess.run("apt-get update -qq && apt-get install -y -qq chromium", shell=True, check=True,
                       env=env, timeout=INSTALL_TIMEOUT, capture_output=True)
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired) as e:
        out = getattr(e, "stderr", b"") or b""
        pytest.skip(f"chromium could not be installed with apt-get: {e}; {out.decode(errors='replace')[-300:]}")
    exe = shutil.which("chromium")
    if not exe:
        pytest.skip("apt-get installed chromium but no chromium executable is on PATH")
    return exe


def _chromium_args(exe: str, profile, *extra: str) -> list[str]:
    return [
        exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
        # Every host name fails to resolve: nothing outside the page (or loopback) can load.
        "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
        f"--user-data-dir={profile}", "--window-size=800,600", "--virtual-time-budget=4000", *extra,
    ]


def screenshot(exe: str, url: str, tmp_path, name: str) -> np.ndarray:
    png = tmp_path / f"{name}.png"
    subprocess.run(_chromium_args(exe, tmp_path / f"profile-{name}", f"--screenshot={png}", url),
                   check=True, timeout=RENDER_TIMEOUT, capture_output=True)
    return np.asarray(Image.open(png).convert("RGB"), dtype=np.int16)


def dump_dom(exe: str, url: str, tmp_path, name: str) -> str:
    out = subprocess.run(_chromium_args(exe, tmp_path / f"profile-{name}", "--dump-dom", url),
                         check=True, timeout=RENDER_TIMEOUT, capture_output=True, text=True)
    return out.stdout


def orange_fraction(img: np.ndarray) -> float:
    """Share of pixels of the cylinder's orange (lit or shaded, blended with the
    background at the primitives' opacity): red high, green middling, blue low."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return float(np.mean((r > 150) & (r - b > 90) & (g > 0.3 * r) & (g < 0.85 * r)))


def big_cylinder_model() -> WorldModel:
    return WorldModel([
        Cylinder(id=1, center=[0, 0, 0.5], axis=[0, 0, 1], radius=0.35, height=1.0, inliers=1, rms=0.001),
        Plane(id=2, normal=[0, 0, 1], offset=0.0, polygon=[[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]),
    ])


def test_static_page_renders_the_scene_offline(chromium, tmp_path):
    scene = tmp_path / "scene.html"
    html = pv.preview_html(big_cylinder_model())
    scene.write_text(html, encoding="utf-8")
    empty = tmp_path / "empty.html"
    empty.write_text(pv.preview_html(WorldModel([])), encoding="utf-8")

    shot = screenshot(chromium, scene.as_uri(), tmp_path, "scene")
    blank = screenshot(chromium, empty.as_uri(), tmp_path, "empty")
    assert shot.shape == (600, 800, 3)
    # Not blank: the picture varies, and the cylinder's orange covers a good part of it
    # where a scene without it has none.
    assert shot.std() > 20
    assert orange_fraction(shot) > 0.05, orange_fraction(shot)
    assert orange_fraction(blank) < 0.002
    # The orange is where the cylinder is: around the middle of the view.
    mask = (shot[..., 0] > 150) & (shot[..., 0] - shot[..., 2] > 90)
    ys, xs = np.nonzero(mask)
    assert abs(np.median(xs) - 400) < 150 and abs(np.median(ys) - 300) < 150


def test_static_page_replays_every_command(chromium, tmp_path, rng):
    from tests.test_preview import decode, synthetic_model, synthetic_scan

    points, _ = synthetic_scan(rng)
    from worldmodel.scan import Scan

    html = pv.preview_html(synthetic_model(), scan=Scan(points))
    page = tmp_path / "full.html"
    page.write_text(html, encoding="utf-8")
    dom = dump_dom(chromium, page.as_uri(), tmp_path, "full")
    m = re.search(r'data-worldmodel-loaded="(\d+)"', dom)
    assert m, "the page's command replay did not finish (a script error?)"
    assert int(m.group(1)) == len(decode(html))


def test_live_viewer_renders_the_scene(chromium, tmp_path):
    with pv.LiveServer() as server:
        vis = server.visualizer()
        try:
            pv.build_scene(vis, big_cylinder_model())
            shot = screenshot(chromium, server.web_url, tmp_path, "live")
        finally:
            vis.close()  # its zmq socket (then the server)
    assert orange_fraction(shot) > 0.05, orange_fraction(shot)
