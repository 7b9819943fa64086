"""plantnav_node against an independent DDS: Eclipse Cyclone DDS (PyPI
`cyclonedds`) as the ROS 2 peer, under the exact ROS 2 type names.

Run it inside its own network namespace (scripts/ros2_interop.sh does:
`unshare --net`, `ip link set lo up`); Cyclone uses unicast discovery on
127.0.0.1 only, since multicast on lo is unreliable.

    python3 scripts/ros2_interop.py --node target/debug/plantnav_node \
        --frames-example target/debug/examples/interop_frames

It writes the crate scene's frames (colour, depth, camera info, pose),
starts the node on ROS_DOMAIN_ID 17, publishes them from Cyclone and
checks the OccupancyGrid it gets back (the crate's faces lethal, open
floor free), a late joiner's transient_local copy, that another domain
hears nothing, the goal → stuck event, a flood of malformed messages, and
a clean shutdown; then a second node takes the camera pose from TF (a
latched /tf_static and /tf). Prints `N passed, N failed`.
"""

import argparse
import json
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass

DOMAIN = 17
CYCLONE_CONFIG = """<CycloneDDS><Domain Id="any">
  <General><Interfaces><NetworkInterface name="lo"/></Interfaces><AllowMulticast>false</AllowMulticast></General>
  <Discovery><ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>40</MaxAutoParticipantIndex>
    <Peers><Peer Address="127.0.0.1"/></Peers></Discovery>
</Domain></CycloneDDS>"""
os.environ["CYCLONEDDS_URI"] = CYCLONE_CONFIG

from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import array, float32, float64, int8, int32, sequence, uint8, uint32  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402


# The ROS 2 messages as rmw_cyclonedds names them.
@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class Image(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header
    height: uint32
    width: uint32
    encoding: str
    is_bigendian: uint8
    step: uint32
    data: sequence[uint8]


@dataclass
class RegionOfInterest(IdlStruct, typename="sensor_msgs::msg::dds_::RegionOfInterest_"):
    x_offset: uint32
    y_offset: uint32
    height: uint32
    width: uint32
    do_rectify: bool


@dataclass
class CameraInfo(IdlStruct, typename="sensor_msgs::msg::dds_::CameraInfo_"):
    header: Header
    height: uint32
    width: uint32
    distortion_model: str
    d: sequence[float64]
    k: array[float64, 9]
    r: array[float64, 9]
    p: array[float64, 12]
    binning_x: uint32
    binning_y: uint32
    roi: RegionOfInterest


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header
    pose: Pose


@dataclass
class MapMetaData(IdlStruct, typename="nav_msgs::msg::dds_::MapMetaData_"):
    map_load_time: Time
    resolution: float32
    width: uint32
    height: uint32
    origin: Pose


@dataclass
class OccupancyGrid(IdlStruct, typename="nav_msgs::msg::dds_::OccupancyGrid_"):
    header: Header
    info: MapMetaData
    data: sequence[int8]


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3
    rotation: Quaternion


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header
    child_frame_id: str
    transform: Transform


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped]


XCDR1 = Policy.DataRepresentation(use_cdrv0_representation=True)
RELIABLE = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(10), XCDR1)
MAP = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.TransientLocal, Policy.History.KeepLast(1), XCDR1)
EVENTS = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(100), XCDR1)

results = []


def check(name, ok, detail=""):
    results.append(ok)
    print(f"{'PASS' if ok else 'FAIL'} {name}{': ' + detail if detail else ''}", flush=True)


def node_config(repo, pose=""):
    return f"""# written by scripts/ros2_interop.py
head = "{repo}/models/plantnav_scene.head.json"
{pose}

[model]
model = "{repo}/models/plantnav_scene.onnx"
threads = 2

[navigator.costmap]
origin = [-1.0, -3.0]
size = [6.0, 6.0]
"""


class Peer:
    def __init__(self, domain):
        self.dp = DomainParticipant(domain)
        t = lambda name, ty: Topic(self.dp, "rt/" + name, ty)  # noqa: E731
        self.colour = DataWriter(self.dp, t("camera/color/image_raw", Image), RELIABLE)
        self.depth = DataWriter(self.dp, t("camera/aligned_depth_to_color/image_raw", Image), RELIABLE)
        self.info = DataWriter(self.dp, t("camera/color/camera_info", CameraInfo), RELIABLE)
        self.pose = DataWriter(self.dp, t("plantnav/camera_pose", PoseStamped), RELIABLE)
        self.goal = DataWriter(self.dp, t("goal_pose", PoseStamped), RELIABLE)
        self.costmap_topic = t("plantnav/costmap", OccupancyGrid)
        self.costmap = DataReader(self.dp, self.costmap_topic, MAP)
        self.events = DataReader(self.dp, t("plantnav/events", String), EVENTS)


def header(sec, nanosec, frame="camera_color_optical_frame"):
    return Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame)


def publish_frame(peer, m, f, folder, sec=None, nanosec=None, colour_override=None, tf=None):
    sec = f["sec"] if sec is None else sec
    nanosec = f["nanosec"] if nanosec is None else nanosec
    w, h = m["width"], m["height"]
    with open(os.path.join(folder, f["rgb"]), "rb") as fh:
        rgb = fh.read()
    with open(os.path.join(folder, f["depth"]), "rb") as fh:
        depth = fh.read()
    peer.info.write(CameraInfo(header(sec, nanosec), h, w, "plumb_bob", [0.0] * 5, m["k"],
                               [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], m["p"], 0, 0, RegionOfInterest(0, 0, 0, 0, False)))
    colour = colour_override or Image(header(sec, nanosec), h, w, "rgb8", 0, w * 3, list(rgb))
    peer.colour.write(colour)
    peer.depth.write(Image(header(sec, nanosec), h, w, "16UC1", 0, w * 2, list(depth)))
    p, q = f["position"], f["orientation_xyzw"]
    if tf is None:
        peer.pose.write(PoseStamped(header(sec, nanosec, "map"), Pose(Point(*p), Quaternion(*q))))
    else:
        t = TransformStamped(header(sec, nanosec, "odom"), "camera_color_optical_frame", Transform(Vector3(*p), Quaternion(*q)))
        tf.write(TFMessage([t]))


def wait_costmap(reader, sec, nanosec, timeout):
    """The newest costmap whose stamp is at least (sec, nanosec)."""
    end = time.time() + timeout
    best = None
    while time.time() < end:
        for g in reader.take(N=10):
            if (g.header.stamp.sec, g.header.stamp.nanosec) >= (sec, nanosec):
                best = g
        if best is not None:
            return best
        time.sleep(0.05)
    return None


def cell(g, x, y):
    i = int((x - g.info.origin.position.x) / g.info.resolution)
    j = int((y - g.info.origin.position.y) / g.info.resolution)
    return g.data[j * g.info.width + i]


def check_cells(name, g, m):
    if g is None:
        check(name, False, "no costmap")
        return
    lethal = [cell(g, *p) for p in m["lethal"]]
    free = [cell(g, *p) for p in m["free"]]
    check(name, all(v == 100 for v in lethal) and all(v == 0 for v in free), f"lethal {lethal}, free {free}")


def events(reader, seconds):
    out, end = [], time.time() + seconds
    while time.time() < end:
        out += [json.loads(s.data) for s in reader.take(N=50)]
        time.sleep(0.05)
    return out


def node_stats(log_path):
    """The counts the node prints when it stops: frames, dropped, costmaps."""
    with open(log_path) as f:
        m = re.search(r"stopped: NodeStats \{ frames: (\d+), dropped: (\d+), costmaps: (\d+)", f.read())
    return tuple(int(v) for v in m.groups()) if m else None


def tf_phase(args, m, frames_dir, work):
    """The camera pose from TF: map → odom latched on /tf_static before the
    node starts, odom → camera on /tf with every frame."""
    dp = DomainParticipant(DOMAIN)
    static = DataWriter(dp, Topic(dp, "rt/tf_static", TFMessage), MAP)
    ident = Transform(Vector3(0.0, 0.0, 0.0), Quaternion(0.0, 0.0, 0.0, 1.0))
    static.write(TFMessage([TransformStamped(header(0, 0, "map"), "odom", ident)]))
    cfg = os.path.join(work, "node_tf.toml")
    with open(cfg, "w") as f:
        f.write(node_config(args.repo, '[pose]\nsource = "tf"\n'))
    log_path = os.path.join(work, "node_tf.log")
    log = open(log_path, "w")
    # The node's own default log filter (no RUST_LOG), which the log checks below are about.
    env = {k: v for k, v in os.environ.items() if k != "RUST_LOG"}
    env["ROS_DOMAIN_ID"] = str(DOMAIN)
    code = None
    node = subprocess.Popen([args.node, "--config", cfg], stdout=log, stderr=subprocess.STDOUT, env=env)
    try:
        peer = Peer(DOMAIN)
        tf = DataWriter(peer.dp, Topic(peer.dp, "rt/tf", TFMessage), RELIABLE)
        end = time.time() + 30
        while time.time() < end and len(tf.get_matched_subscriptions()) == 0:
            time.sleep(0.1)
        time.sleep(1.0)
        frames = m["frames"]
        for f in frames[:8]:
            publish_frame(peer, m, f, frames_dir, tf=tf)
            time.sleep(0.15)
        last = frames[7]
        g = wait_costmap(peer.costmap, last["sec"], last["nanosec"], 60)
        check_cells("camera pose from TF (latched /tf_static + /tf): crate lethal, floor free", g, m)
        # SIGTERM (what systemd and launch files send) stops it as cleanly as SIGINT.
        node.send_signal(signal.SIGTERM)
        try:
            code = node.wait(timeout=15)
        except subprocess.TimeoutExpired:
            code = None
    finally:
        if node.poll() is None:
            node.kill()
        log.close()
    check("clean shutdown on SIGTERM", code == 0, f"exit code {code}")
    stats = node_stats(log_path)
    check("TF node processed the frames", stats is not None and stats[0] >= 7, f"frames, dropped, costmaps = {stats}")
    with open(log_path, encoding="utf-8", errors="replace") as f:
        text = f.read()
    check("logs into a file carry no colour codes", "\x1b[" not in text, f"{text.count(chr(27))} escapes")
    ort_info = [l for l in text.splitlines() if re.search(r" INFO ort\b", l)]
    check("ONNX Runtime logs at warn by default", not ort_info, f"{len(ort_info)} INFO lines, first {ort_info[:1]}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--node", required=True)
    ap.add_argument("--frames-example", required=True)
    ap.add_argument("--repo", default=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    args = ap.parse_args()
    work = tempfile.mkdtemp(prefix="plantnav_interop_")
    frames_dir = os.path.join(work, "frames")
    subprocess.run([args.frames_example, "--out", frames_dir, "--frames", "22"], check=True, timeout=300)
    with open(os.path.join(frames_dir, "frames.json")) as f:
        m = json.load(f)
    cfg = os.path.join(work, "node.toml")
    with open(cfg, "w") as f:
        f.write(node_config(args.repo))
    log = open(os.path.join(work, "node.log"), "w")
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN), RUST_LOG="info,rustdds=warn")
    node = subprocess.Popen([args.node, "--config", cfg], stdout=log, stderr=subprocess.STDOUT, env=env)
    try:
        run(args, m, frames_dir, node)
    finally:
        if node.poll() is None:
            node.kill()
        log.close()
        stats = node_stats(os.path.join(work, "node.log"))
        # 22 good frames went out; the flood sent about 1950 malformed messages.
        check("the node saw the frames and the malformed messages", stats is not None and stats[0] >= 21 and stats[1] >= 1500,
              f"frames, dropped, costmaps = {stats}")
        if results.count(False):
            with open(os.path.join(work, "node.log")) as f:
                print("--- node log (tail)\n" + f.read()[-3000:])
    tf_phase(args, m, frames_dir, work)
    failed = results.count(False)
    print(f"{len(results) - failed} passed, {failed} failed")
    sys.exit(1 if failed else 0)


def run(args, m, frames_dir, node):
    peer = Peer(DOMAIN)
    other = DomainParticipant(DOMAIN + 1)
    other_costmap = DataReader(other, Topic(other, "rt/plantnav/costmap", OccupancyGrid), MAP)
    # Discovery: wait until the node's readers match our writers.
    end = time.time() + 30
    while time.time() < end and len(peer.colour.get_matched_subscriptions()) == 0:
        time.sleep(0.1)
    check("discovery (Cyclone writer matched the node's reader)", len(peer.colour.get_matched_subscriptions()) > 0)
    time.sleep(1.0)

    frames = m["frames"]
    for f in frames[:10]:
        publish_frame(peer, m, f, frames_dir)
        time.sleep(0.15)
    last = frames[9]
    g = wait_costmap(peer.costmap, last["sec"], last["nanosec"], 60)
    check("costmap received from the node", g is not None)
    if g is not None:
        check(
            "OccupancyGrid header and info",
            g.header.frame_id == "map" and abs(g.info.resolution - 0.05) < 1e-6 and (g.info.width, g.info.height) == (120, 120),
            f"frame {g.header.frame_id!r}, {g.info.width}x{g.info.height} @ {g.info.resolution}",
        )
    check_cells("crate lethal, open floor free", g, m)

    late = DataReader(peer.dp, peer.costmap_topic, MAP)
    g_late = wait_costmap(late, last["sec"], last["nanosec"], 10)
    check("late joiner gets the latest costmap (transient_local)", g_late is not None)
    check("nothing on another ROS_DOMAIN_ID", len(other_costmap.take(N=10)) == 0)

    # The goal on the crate's face: the node says it is stuck.
    gx, gy = m["lethal"][0]
    peer.goal.write(PoseStamped(header(0, 0, "map"), Pose(Point(gx, gy, 0.0), Quaternion(0.0, 0.0, 0.0, 1.0))))
    time.sleep(0.5)
    publish_frame(peer, m, frames[10], frames_dir)
    ev = events(peer.events, 5)
    kinds = [e.get("event") for e in ev]
    stuck = [e for e in ev if e.get("event") == "stuck"]
    check("goal and stuck events (std_msgs/String JSON)", "goal" in kinds and bool(stuck) and bool(stuck[0]["blocking_points"]),
          f"events {kinds}")

    # A flood: 2000 messages, most malformed, good frames among them.
    w, h = m["width"], m["height"]
    sent = 0
    good = frames[11:22]
    gi = 0
    while sent < 2000:
        k = sent % 10
        f = good[min(gi, len(good) - 1)]
        if sent % 180 == 179 and gi < len(good):
            publish_frame(peer, m, good[gi], frames_dir)
            gi += 1
            sent += 4
            time.sleep(0.05)
            continue
        hd = header(f["sec"], f["nanosec"])
        if k == 0:
            peer.colour.write(Image(hd, h, w, "yuv422", 0, w * 2, [0] * 16))
        elif k == 1:
            peer.colour.write(Image(hd, h, w, "rgb8", 0, w * 3, [0] * 100))
        elif k == 2:
            peer.depth.write(Image(hd, h, w, "16UC1", 0, w * 2, [0] * (w * 2 * h - 3)))
        elif k == 3:
            peer.pose.write(PoseStamped(header(f["sec"], f["nanosec"], "map"), Pose(Point(math.nan, 0.0, 0.0), Quaternion(0.0, 0.0, 0.0, 1.0))))
        elif k == 4:
            peer.pose.write(PoseStamped(header(f["sec"], f["nanosec"], "map"), Pose(Point(0.0, 0.0, 0.0), Quaternion(0.0, 0.0, 0.0, 0.0))))
        elif k == 5:
            peer.colour.write(Image(header(1, 0), 8, 8, "rgb8", 0, 24, [0] * 192))  # out of order
        elif k == 6:
            peer.depth.write(Image(hd, 0, 0, "32FC1", 0, 0, []))
        elif k == 7:
            peer.info.write(CameraInfo(hd, h, w, "plumb_bob", [], [math.nan] * 9, [0.0] * 9, [0.0] * 12, 0, 0,
                                       RegionOfInterest(0, 0, 0, 0, False)))
        elif k == 8:
            peer.colour.write(Image(header(f["sec"], 2_000_000_000), h, w, "rgb8", 0, w * 3, [0] * 16))
        else:
            peer.goal.write(PoseStamped(header(0, 0, "map"), Pose(Point(math.inf, 0.0, 0.0), Quaternion(0.0, 0.0, 0.0, 1.0))))
        sent += 1
        if sent % 50 == 0:
            time.sleep(0.01)
    time.sleep(1.0)
    check("node alive after the flood", node.poll() is None, f"exit code {node.poll()}")
    last = good[gi - 1]
    g = wait_costmap(peer.costmap, last["sec"], last["nanosec"], 60)
    check_cells("costmap still right after the flood", g, m)
    ev = events(peer.events, 2)
    check("dropped messages reported", any(e.get("event") == "dropped" for e in ev), f"{len(ev)} events")

    node.send_signal(signal.SIGINT)
    try:
        code = node.wait(timeout=15)
    except subprocess.TimeoutExpired:
        code = None
    check("clean shutdown on SIGINT", code == 0, f"exit code {code}")


if __name__ == "__main__":
    main()
