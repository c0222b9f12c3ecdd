"""Screenshots of TensorBoard showing a run while it is still going (headless Chromium, loopback only).

    python tools/tensorboard_screenshots.py [--out docs/tensorboard] [--port 6123]

Starts a 120 s run of the app (MLP, moderate uncertainty, 8 environments) in a temporary directory, serves it
with TensorBoard on 127.0.0.1, waits until the run has streamed some seconds of flight, takes screenshots of
the Custom Scalars dashboard (the W3 charts, command/reference/actual overlays) with headless Chromium
(Debian package ``chromium``), checks that the run was still going when they were taken, then stops both.
"""

from __future__ import annotations

import argparse
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "tensorboard")
    p.add_argument("--port", type=int, default=6123)
    a = p.parse_args()
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        print("needs headless Chromium: apt-get install chromium", file=sys.stderr)
        return 2
    a.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        run = subprocess.Popen([sys.executable, "-m", "hsuav_torch.run", "sim.duration=120", "sim.batch_size=8",
                                "uncertainty=moderate", "logger.flush_s=1", "sim.progress=false",
                                f"hydra.run.dir={run_dir}"], cwd=ROOT)
        board = subprocess.Popen([sys.executable, "-m", "tensorboard.main", "--logdir", str(run_dir), "--host",
                                  "127.0.0.1", "--port", str(a.port), "--reload_interval", "1"],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            base = f"http://127.0.0.1:{a.port}"
            deadline = time.time() + 180
            while time.time() < deadline:  # TensorBoard up and the run streaming for a while
                try:
                    urllib.request.urlopen(base, timeout=2)
                    events = list((run_dir / "tensorboard").glob("events.out.tfevents.*"))
                    if events and events[0].stat().st_size > 400_000:
                        break
                except OSError:
                    pass
                time.sleep(1.0)
            time.sleep(3.0)  # one more reload of the events by TensorBoard
            # The Custom Scalars dashboard draws without WebGL (the Time Series one shows empty cards headless).
            shots = {"custom_scalars": f"{base}/?darkMode=false#custom_scalars"}
            for name, url in shots.items():
                subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                                "--window-size=1600,2200", "--virtual-time-budget=20000",
                                f"--screenshot={a.out / (name + '.png')}", url], check=True, timeout=120,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            still_running = run.poll() is None
            print(f"screenshots in {a.out}; the run was {'still going' if still_running else 'already finished'}")
            return 0 if still_running else 1
        finally:
            run.send_signal(signal.SIGINT)
            board.terminate()
            run.wait(timeout=120)
            board.wait(timeout=60)


if __name__ == "__main__":
    sys.exit(main())
