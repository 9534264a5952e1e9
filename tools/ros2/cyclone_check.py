#!/usr/bin/env python3
"""salon node against a second, independent DDS implementation: Eclipse Cyclone DDS (the Python
package `cyclonedds`, which ships its C library; the default middleware of ROS 2 Humble).

A simulated recording is played onto DDS by `salon replay --publish`, except its IMU topic: that
comes from Cyclone, which publishes sensor_msgs/Imu built here from the recording's own samples
(salon sim's CSV beside it), in step with the player's nav_msgs/Odometry, which Cyclone reads. `salon node` maps it all, and Cyclone subscribes to the
node's nav_msgs/OccupancyGrid on /salon/costmap. Checks:

* Cyclone receives the costmaps, with the map's size and resolution, and values in -1..100;
* the node took every IMU message Cyclone sent (its summary counts them) and learned from them
  (rows of experience need roughness, and roughness needs the IMU).

    python3 tools/ros2/cyclone_check.py --salon target/release/salon

Needs `pip install cyclonedds` and a salon built with `--features ros2`; without cyclonedds it
says so and exits 77 (skipped), except in CI (CI=true), where that is a failure.
"""

import argparse
import csv
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field

try:
    from cyclonedds.core import Qos, Policy
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.idl import IdlStruct
    from cyclonedds.idl.types import array, float32, float64, int8, int32, sequence, uint32
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
except ImportError:
    if os.environ.get("CI") == "true":
        print("cyclone_check: FAILED: the Python package cyclonedds is not installed", file=sys.stderr)
        sys.exit(1)
    print("cyclone_check: skipped: pip install cyclonedds")
    sys.exit(77)


# ROS 2 messages as DDS types: rmw names them pkg::msg::dds_::Name_.
@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class MapMetaData(IdlStruct, typename="nav_msgs::msg::dds_::MapMetaData_"):
    map_load_time: Time = field(default_factory=Time)
    resolution: float32 = 0.0
    width: uint32 = 0
    height: uint32 = 0
    origin: Pose = field(default_factory=Pose)


@dataclass
class OccupancyGrid(IdlStruct, typename="nav_msgs::msg::dds_::OccupancyGrid_"):
    header: Header = field(default_factory=Header)
    info: MapMetaData = field(default_factory=MapMetaData)
    data: sequence[int8] = field(default_factory=list)


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose = field(default_factory=Pose)
    covariance: array[float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist = field(default_factory=Twist)
    covariance: array[float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


@dataclass
class Imu(IdlStruct, typename="sensor_msgs::msg::dds_::Imu_"):
    header: Header = field(default_factory=Header)
    orientation: Quaternion = field(default_factory=Quaternion)
    orientation_covariance: array[float64, 9] = field(default_factory=lambda: [0.0] * 9)
    angular_velocity: Vector3 = field(default_factory=Vector3)
    angular_velocity_covariance: array[float64, 9] = field(default_factory=lambda: [0.0] * 9)
    linear_acceleration: Vector3 = field(default_factory=Vector3)
    linear_acceleration_covariance: array[float64, 9] = field(default_factory=lambda: [0.0] * 9)


def fail(message):
    print(f"cyclone_check: FAILED: {message}", file=sys.stderr)
    sys.exit(1)


def run(salon, *args, **kw):
    return subprocess.run([salon, *args], check=True, capture_output=True, text=True, **kw)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--salon", default="target/release/salon")
    parser.add_argument("--seconds", type=float, default=10.0)
    args = parser.parse_args()
    domain = 150 + os.getpid() % 50
    work = tempfile.mkdtemp(prefix="salon-cyclone-")
    try:
        rec = os.path.join(work, "rec")
        run(args.salon, "sim", "--duration", str(args.seconds), "--seed", "5", "--camera-every", "10", "--out", rec)
        codebook = os.path.join(work, "codebook.bin")
        run(args.salon, "codebook", "fit", "--images", os.path.join(rec, "camera"), "--k", "8", "--out", codebook)
        profile = os.path.join(work, "atv.toml")
        repo = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        text = open(os.path.join(repo, "profiles", "atv.toml")).read()
        text = re.sub(r'^codebook_file = ".*"$', f'codebook_file = "{codebook}"', text, count=1, flags=re.M)
        open(profile, "w").write(text)
        imu_topic = re.search(r'^imu = "(.*)"$', text, flags=re.M).group(1)
        with open(os.path.join(rec, "imu.csv")) as f:
            samples = list(csv.DictReader(f))

        participant = DomainParticipant(domain)
        sensor_qos = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5))
        maps_qos = Qos(Policy.Reliability.Reliable(max_blocking_time=100_000_000), Policy.History.KeepLast(10))
        costmaps = DataReader(participant, Topic(participant, "rt/salon/costmap", OccupancyGrid), qos=maps_qos)
        imu_writer = DataWriter(participant, Topic(participant, "rt" + imu_topic, Imu), qos=sensor_qos)

        node = subprocess.Popen(
            [args.salon, "node", "--profile", profile, "--domain", str(domain), "--until-idle", "4",
             "--report-every", "0", "--out", os.path.join(work, "node")],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        player = subprocess.Popen(
            [args.salon, "replay", "--publish", "--bag", os.path.join(rec, "recording.mcap"), "--domain", str(domain),
             "--discovery-wait", "4", "--exclude", imu_topic],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        # The IMU goes out beside the player's messages, at the recorded pace: Cyclone listens to
        # the player's odometry (another type it decodes) and keeps its samples' times in step with it.
        odometry = DataReader(participant, Topic(participant, "rt/odom", Odometry), qos=sensor_qos)
        deadline, anchor = time.monotonic() + 60, None
        while anchor is None and time.monotonic() < deadline:
            for o in odometry.take(N=1):
                if isinstance(o, Odometry):
                    anchor = (time.monotonic(), o.header.stamp.sec + 1e-9 * o.header.stamp.nanosec)
            time.sleep(0.005)
        if anchor is None:
            fail("Cyclone heard no nav_msgs/Odometry from the player within 60 s")
        sent, grids = 0, []
        for s in samples:
            t = float(s["time"])
            while time.monotonic() - anchor[0] < t - anchor[1]:
                grids.extend(costmaps.take(N=10))
                time.sleep(0.001)
            ns = int(round(t * 1e9))
            imu_writer.write(Imu(
                header=Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id="base_link"),
                angular_velocity=Vector3(float(s["wx"]), float(s["wy"]), float(s["wz"])),
                linear_acceleration=Vector3(float(s["ax"]), float(s["ay"]), float(s["az"]))),
                timestamp=ns)  # the source timestamp: the log time, as the player's
            sent += 1
        player.wait(timeout=120)
        deadline = time.monotonic() + 10
        while node.poll() is None and time.monotonic() < deadline:
            grids.extend(costmaps.take(N=10))
            time.sleep(0.05)
        if node.wait(timeout=30) != 0:
            fail(f"salon node failed: {node.stderr.read()[-2000:]}")
        grids.extend(costmaps.take(N=100))

        summary = open(os.path.join(work, "node", "summary.md")).read()
        row = re.search(rf"\| `{re.escape(imu_topic)}` \| sensor_msgs/Imu \| (\d+) \| (\d+) \|", summary)
        if not row or int(row.group(1)) != sent or int(row.group(2)) != sent:
            fail(f"the node did not take the {sent} IMU messages Cyclone sent:\n{summary}")
        rows = int(re.search(r"Buffer: (\d+) rows", summary).group(1))
        if rows == 0:
            fail(f"the node learned nothing from Cyclone's IMU:\n{summary}")
        grids = [g for g in grids if isinstance(g, OccupancyGrid)]
        if len(grids) < 3:
            fail(f"Cyclone received {len(grids)} costmaps from the node")
        for g in grids:
            if len(g.data) != g.info.width * g.info.height or g.info.width == 0:
                fail(f"a costmap of {g.info.width} x {g.info.height} cells carries {len(g.data)} values")
            if min(g.data) < -1 or max(g.data) > 100:
                fail(f"costmap values outside -1..100: {min(g.data)}..{max(g.data)}")
        known = sum(v >= 0 for v in grids[-1].data)
        print(f"cyclone_check: ok: Cyclone DDS sent {sent} IMU messages, all taken by salon node "
              f"({rows} rows of experience), and received {len(grids)} costmaps of "
              f"{grids[-1].info.width} x {grids[-1].info.height} cells at {grids[-1].info.resolution:.2f} m "
              f"({known} known in the last)")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
