"""Screenshots of recordings: bad inputs fail before anything starts, naming the file or option; a
rendered recording shows its own content at the chosen time (slow: headless Chromium, minutes)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

rr = pytest.importorskip("rerun")
import rerun.blueprint as rrb  # noqa: E402

from lavaman_rl.viz.screenshot import check_recording, find_chromium, png_size, screenshot  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MAGENTA, GREEN = (255, 0, 255), (0, 200, 0)


def two_step_recording(path: Path) -> Path:
    """A 64 x 64 image, solid magenta at ``step`` 0 and solid green at ``step`` 1, in one view."""
    rec = rr.RecordingStream("lavaman_screenshot_test")
    rec.save(str(path))
    rec.send_blueprint(rrb.Blueprint(rrb.Spatial2DView(origin="/image", name="image"), collapse_panels=False))
    for step, colour in enumerate((MAGENTA, GREEN)):
        rec.set_time("step", sequence=step)
        rec.log("image", rr.Image(np.broadcast_to(np.array(colour, np.uint8), (64, 64, 3)).copy()))
    rec.flush()
    rec.disconnect()
    return path


def empty_recording(path: Path) -> Path:
    rec = rr.RecordingStream("lavaman_screenshot_test")
    rec.save(str(path))
    rec.flush()
    rec.disconnect()
    return path


# -- inputs (no Chromium needed) -------------------------------------------------------------------
def test_missing_empty_and_corrupt_recordings_are_named(tmp_path):
    out = tmp_path / "shot.png"
    with pytest.raises(FileNotFoundError, match="nope.rrd.*does not exist"):
        screenshot(tmp_path / "nope.rrd", out)
    (tmp_path / "zero.rrd").write_bytes(b"")
    with pytest.raises(ValueError, match=r"zero.rrd.*empty \(0 bytes\)"):
        screenshot(tmp_path / "zero.rrd", out)
    (tmp_path / "junk.rrd").write_bytes(b"this is not a rerun recording\n" * 20)
    with pytest.raises(ValueError, match="junk.rrd.*corrupt"):
        screenshot(tmp_path / "junk.rrd", out)
    with pytest.raises(ValueError, match="nodata.rrd.*holds no logged data"):
        screenshot(empty_recording(tmp_path / "nodata.rrd"), out)
    with pytest.raises(ValueError, match="not a file"):
        check_recording(tmp_path)
    assert not out.exists()


def test_recording_summary_and_option_errors(tmp_path):
    path = two_step_recording(tmp_path / "two.rrd")
    info = check_recording(path)
    assert info.ranges["step"] == (0, 1)  # what the viewer must hold before the screenshot
    assert {"step", "log_tick", "log_time"} <= set(info.timelines) and "log_time" not in info.ranges
    out = tmp_path / "shot.png"
    with pytest.raises(ValueError, match="width x height"):
        screenshot(path, out, width=20)
    with pytest.raises(ValueError, match="timeout"):
        screenshot(path, out, timeout=0)
    with pytest.raises(ValueError, match="panels"):
        screenshot(path, out, panels="folded")
    with pytest.raises(ValueError, match="timeline 'trial' is not in"):
        screenshot(path, out, timeline="trial")
    with pytest.raises(ValueError, match="name the timeline"):
        screenshot(path, out, at=0)
    with pytest.raises(ValueError, match="'log_time' is not a sequence timeline"):
        screenshot(path, out, timeline="log_time", at=0)
    with pytest.raises(ValueError, match="shot.jpg.*expected a .png"):
        screenshot(path, tmp_path / "shot.jpg")
    assert not out.exists()


def test_missing_chromium_says_how_to_install(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.delenv("LAVAMAN_CHROMIUM", raising=False)
    with pytest.raises(FileNotFoundError, match="apt-get install -y chromium"):
        find_chromium()
    (tmp_path / "chromium").write_text("not executable")
    with pytest.raises(FileNotFoundError, match="not an executable file"):
        find_chromium(tmp_path / "chromium")


def test_script_exit_codes_name_the_bad_file(tmp_path):
    (tmp_path / "junk.rrd").write_bytes(b"\x00\x01garbage" * 50)
    for name, want in (("missing.rrd", "does not exist"), ("junk.rrd", "corrupt")):
        p = subprocess.run([sys.executable, str(ROOT / "scripts" / "screenshot_rrd.py"), str(tmp_path / name),
                            str(tmp_path / "out.png")], capture_output=True, text=True, timeout=120)
        assert p.returncode == 2 and name in p.stderr and want in p.stderr, p.stderr
    assert not (tmp_path / "out.png").exists()


# -- rendering (Chromium) --------------------------------------------------------------------------
try:
    CHROMIUM, NO_CHROMIUM = find_chromium(), ""
except FileNotFoundError as e:
    CHROMIUM, NO_CHROMIUM = None, str(e)


def colour_share(png: Path, colour: tuple[int, int, int], tol: int = 40) -> float:
    """Fraction of the screenshot's pixels within ``tol`` of ``colour`` on every channel."""
    from PIL import Image

    a = np.asarray(Image.open(png).convert("RGB")).astype(int)
    return float((np.abs(a - np.array(colour)).max(-1) <= tol).mean())


@pytest.mark.slow
@pytest.mark.timeout(1500)
@pytest.mark.skipif(CHROMIUM is None, reason=f"Chromium is not installed: {NO_CHROMIUM}")
def test_screenshot_shows_the_recording_at_the_chosen_time(tmp_path):
    from PIL import Image

    path = two_step_recording(tmp_path / "two.rrd")
    last, first = tmp_path / "last.png", tmp_path / "first.png"
    res = screenshot(path, last, width=800, height=600, timeout=600, panels="hidden", progress=False)
    assert res["timeline"] == "step" and res["time"] == 1  # the default: the last time of the viewer's timeline
    screenshot(path, first, width=800, height=600, timeout=600, timeline="step", at=0, panels="hidden", progress=False)
    for png in (last, first):
        assert png_size(png.read_bytes()) == (800, 600)
        assert np.asarray(Image.open(png).convert("L"), dtype=float).std() > 10.0  # not blank
    # the logged image fills a good part of the picture, in the colour of the chosen time only
    assert colour_share(last, GREEN) > 0.2 and colour_share(last, MAGENTA) < 0.01
    assert colour_share(first, MAGENTA) > 0.2 and colour_share(first, GREEN) < 0.01
    assert not list(tmp_path.glob(".*.png*"))  # no temporary files left behind
