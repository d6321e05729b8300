"""Interruption and races: Ctrl-C or SIGTERM during a command leaves its outputs as they were
and no temporary file; two processes writing one output never interleave; the live preview
server refuses a non-loopback bind unless asked."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from planning.preview import LiveServer


def _big_scan(path: Path, n: int = 900) -> None:
    """An organized n x n range image of a noisy wall with a ball in front (n^2 points):
    its fit takes several seconds, long enough to be interrupted in the middle of the work."""
    rng = np.random.default_rng(0)
    u, v = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n))
    z = 3.0 + 0.002 * rng.normal(size=u.shape)
    ball = u**2 + v**2 < 0.3**2
    z[ball] -= np.sqrt(0.3**2 - u[ball] ** 2 - v[ball] ** 2)
    np.save(path, np.stack([u * z / 3, v * z / 3, z], axis=-1))


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _snapshot(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}


@pytest.fixture(scope="module")
def big_scan(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("scan") / "wall.npy"
    _big_scan(path)
    return path


@pytest.mark.slow
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_during_fit_leaves_the_output_directory_unchanged(tmp_path, big_scan, sig, code):
    out = tmp_path / "out"
    out.mkdir()
    (out / "model.json").write_text('{"an": "earlier model"}\n')
    np.save(out / "labels.npy", np.arange(3))
    before = _snapshot(out)
    proc = subprocess.Popen([sys.executable, "-m", "worldmodel", "--quiet", "fit", str(big_scan),
                             "-o", str(out / "model.json"), "--point-labels", str(out / "labels.npy")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            # a runner started in the background ignores SIGINT, and children inherit that
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # Past the imports and the loading (about 1.5 s of CPU here), inside the segmentation.
    deadline = time.monotonic() + 120
    while proc.poll() is None and _cpu_seconds(proc.pid) < 3.0 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the fit ended before it could be interrupted"
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == code, stderr
    assert len(stderr.strip().splitlines()) == 1 and "Traceback" not in stderr
    assert _snapshot(out) == before  # unchanged, and no temporary file beside the outputs


def test_two_writers_of_one_output_never_interleave(tmp_path):
    """Two meshes of different scans written to one file at once: the file is afterwards one
    of the two complete meshes (the last rename wins), and no temporary file remains."""
    import trimesh

    scans = []
    for k, n in enumerate((300, 340)):
        p = tmp_path / f"s{k}.npy"
        u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
        np.save(p, np.stack([u, v, 2.0 + 0.1 * u * v], axis=-1))
        scans.append(p)
    out = tmp_path / "out" / "raw.ply"
    out.parent.mkdir()
    for _ in range(3):
        procs = [subprocess.Popen([sys.executable, "-m", "worldmodel", "--quiet", "mesh", str(s), "-o", str(out)],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) for s in scans]
        for p in procs:
            p.communicate(timeout=120)  # waits, and closes the stderr pipe
        assert [p.returncode for p in procs] == [0, 0]
        assert [p.name for p in out.parent.iterdir()] == ["raw.ply"]
        mesh = trimesh.load(out, process=False)
        assert len(mesh.vertices) in (300 * 300, 340 * 340)
        assert len(mesh.faces) == 2 * (len(mesh.vertices) ** 0.5 - 1) ** 2


@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.10", "example.org", "::"])
def test_live_server_refuses_a_non_loopback_bind(host):
    with pytest.raises(ValueError, match="loopback addresses only"):
        LiveServer(host=host)
