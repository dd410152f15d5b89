"""Render a Rerun recording's view to PNG: Rerun's web viewer on 127.0.0.1, driven in headless Chromium.

    python scripts/screenshot_rrd.py runs/main_job/rollouts_lavaman.rrd docs/img/rollouts.png
    python scripts/screenshot_rrd.py eval.rrd eval.png --width 1600 --height 1000 --panels collapsed
    python scripts/screenshot_rrd.py eval.rrd step3.png --timeline step --time 3 --timeout 600

Needs Chromium (Debian/Ubuntu: ``sudo apt-get install -y chromium``). Waits until the viewer holds
the whole file and its picture has settled (software rendering: seconds for a small file, minutes for
a large one), then writes the PNG atomically. See ``lavaman_rl/viz/screenshot.py`` and docs/recordings.md.
Exit codes: 0 written, 2 bad input (missing or corrupt .rrd, bad option, no Chromium), 1 the viewer failed.
"""

from __future__ import annotations

import argparse
import sys

from lavaman_rl.viz.screenshot import PANELS, ScreenshotError, screenshot


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("rrd", help="the recording (.rrd)")
    ap.add_argument("png", help="the PNG to write")
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--height", type=int, default=800)
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds for the whole run (default 300)")
    ap.add_argument("--timeline", default=None,
                    help="timeline to show (default: the viewer's, `step` in the project's files)")
    ap.add_argument("--time", type=int, default=None, help="time on --timeline to show (default: its last)")
    ap.add_argument("--panels", choices=PANELS, default="default",
                    help="the viewer's blueprint, selection and time panels: as opened, collapsed or hidden")
    ap.add_argument("--chromium", default=None, help="Chromium executable (default: $LAVAMAN_CHROMIUM, then PATH)")
    args = ap.parse_args(argv)
    try:
        res = screenshot(args.rrd, args.png, width=args.width, height=args.height, timeout=args.timeout,
                         timeline=args.timeline, at=args.time, panels=args.panels, chromium=args.chromium)
    except (FileNotFoundError, ValueError) as e:
        print(f"screenshot_rrd: error: {e}", file=sys.stderr)
        return 2
    except ScreenshotError as e:
        print(f"screenshot_rrd: the viewer failed: {e}", file=sys.stderr)
        return 1
    print(f"wrote {res['png']} ({res['width']}x{res['height']}, timeline {res['timeline']} at {res['time']}) "
          f"in {res['seconds']:.1f} s (recording loaded after {res['load_seconds']:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
