"""Saves a screenshot of a plantnav Rerun recording from the headless viewer.

Usage: python3 scripts/screenshot.py FILE.rrd OUT.png [--port P] [--size 1280x720] [--wait S]

Starts `rerun --headless --bind 127.0.0.1 --port P --window-size SIZE FILE.rrd`
(software Vulkan is enough: Debian's `mesa-vulkan-drivers`), connects with
`rerun.experimental.ViewerClient`, lets the viewer load and lay out the
recording with plantnav's blueprint, saves the screenshot and stops the
viewer. Rerun's config and data folders go to a temp dir, analytics off.
"""

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time

import rerun.experimental as rrx


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording")
    p.add_argument("out")
    p.add_argument("--port", type=int, default=9877)
    p.add_argument("--size", default="1280x720")
    p.add_argument("--wait", type=float, default=20.0, help="seconds to let the viewer load the recording")
    args = p.parse_args()

    # A viewer already on the port would answer instead of ours.
    with socket.socket() as probe:
        if probe.connect_ex(("127.0.0.1", args.port)) == 0:
            print(f"port {args.port} is in use: stop that viewer or pass --port", file=sys.stderr)
            return 1
    home = tempfile.mkdtemp(prefix="plantnav-rerun-")
    env = dict(os.environ, XDG_CONFIG_HOME=f"{home}/config", XDG_DATA_HOME=f"{home}/data", XDG_CACHE_HOME=f"{home}/cache")
    subprocess.run(["rerun", "analytics", "disable"], env=env, capture_output=True, timeout=60)
    cmd = ["rerun", "--headless", "--bind", "127.0.0.1", "--port", str(args.port), "--window-size", args.size,
           args.recording]
    # Its own process group, so that stopping it stops whatever it spawned.
    viewer = subprocess.Popen(
        cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        client = None
        deadline = time.time() + 60
        while client is None:
            if viewer.poll() is not None:
                print(f"the viewer exited: {viewer.stderr.read()[-2000:]}", file=sys.stderr)
                return 1
            try:
                client = rrx.ViewerClient.connect(f"rerun+http://127.0.0.1:{args.port}/proxy")
            except Exception as e:  # noqa: BLE001 - retried until the deadline
                if time.time() > deadline:
                    print(f"could not connect to the viewer: {e}", file=sys.stderr)
                    return 1
                time.sleep(1)
        time.sleep(args.wait)
        out = os.path.abspath(args.out)
        tmp = out + ".tmp.png"
        client.save_screenshot(tmp)
        # The viewer writes the file asynchronously: wait until its size is stable.
        last = -1
        for _ in range(120):
            time.sleep(1)
            size = os.path.getsize(tmp) if os.path.exists(tmp) else -1
            if size > 0 and size == last:
                break
            last = size
        else:
            print("the viewer wrote no complete screenshot", file=sys.stderr)
            return 1
        os.replace(tmp, out)
        print(f"wrote {out}")
        return 0
    finally:
        os.killpg(viewer.pid, signal.SIGTERM)
        try:
            viewer.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(viewer.pid, signal.SIGKILL)
            viewer.wait()


if __name__ == "__main__":
    sys.exit(main())
