"""Regenerates docs/replay.png: a run folder's replay, at one time, as headless Chromium renders it (offline).

    python tools/replay_screenshot.py results/paper_fig3 [--time 5.0] [--out docs/replay.png] [--size 1280x800]

The page is the replay's own scene (drake_afc.replay.show_still: the meshed arm, the surface plate, the contact
force arrow and its label, the camera the replay opens with) as one still frame of StaticHtml, so the picture
does not depend on where the animation happens to be when the browser takes it. Chromium (Debian: ``apt-get
install chromium``) renders WebGL in software (SwiftShader) with every network feature off.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from pydrake.geometry import Meshcat

from drake_afc.replay import load_run, show_still

# Headless, offline: without the background-networking flags Chromium waits on refused connections.
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--use-gl=swiftshader", "--enable-unsafe-swiftshader", "--hide-scrollbars"]


def find_chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path is not None:
            return path
    sys.exit("replay_screenshot: no chromium on PATH (apt-get install -y chromium)")


def screenshot(html_path: Path, png_path: Path, size: str, budget_ms: int = 3000, timeout_s: float = 300) -> None:
    """Renders ``html_path`` in headless Chromium (``size`` "WxH" px) and writes ``png_path``."""
    width, height = (int(v) for v in size.lower().split("x"))
    with tempfile.TemporaryDirectory() as profile:
        command = [find_chromium(), *CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--window-size={width},{height}",
                   f"--virtual-time-budget={budget_ms}", f"--screenshot={png_path}", html_path.resolve().as_uri()]
        subprocess.run(command, check=True, timeout=timeout_s, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    if not png_path.is_file():
        sys.exit(f"replay_screenshot: chromium wrote no {png_path}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path, help="a run folder (drake-afc run ... --out DIR)")
    parser.add_argument("--time", type=float, default=5.0, help="simulated time of the frame (s, default 5)")
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs" / "replay.png")
    parser.add_argument("--size", default="1280x800", help="window size WxH in pixels (default 1280x800)")
    args = parser.parse_args(argv)
    run = load_run(args.run_dir)
    meshcat = Meshcat()
    show_still(run, meshcat, args.time)
    with tempfile.TemporaryDirectory() as folder:
        html_path = Path(folder) / "replay_still.html"
        html_path.write_text(meshcat.StaticHtml())
        screenshot(html_path, args.out.resolve(), args.size)
    print(f"wrote {args.out} ({args.run_dir} at t = {args.time:g} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
