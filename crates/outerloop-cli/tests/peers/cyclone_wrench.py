"""A ROS 2 node that is not ours: CycloneDDS's Python binding publishing
geometry_msgs/msg/WrenchStamped as ROS 2 names it on the wire (type
geometry_msgs::msg::dds_::WrenchStamped_, topic rt/<name>), best effort, on loopback.

Usage: python3 cyclone_wrench.py TOPIC COUNT [FZ]   (e.g. /ft/wrench 100; 50 Hz; frame "ft";
force.x = the message's index (0 with FZ given), force.z = FZ (default -20 N), stamped with the
real-time clock)."""

import os
import sys
import time
from dataclasses import dataclass

os.environ.setdefault(
    "CYCLONEDDS_URI",
    "<CycloneDDS><Domain><General><Interfaces><NetworkInterface name=\"lo\"/>"
    "</Interfaces><AllowMulticast>true</AllowMulticast></General></Domain></CycloneDDS>",
)

import cyclonedds.idl.annotations as annotate  # noqa: E402
from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import float64, int32, uint32  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402


@dataclass
@annotate.final
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
@annotate.final
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
@annotate.final
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
@annotate.final
class Wrench(IdlStruct, typename="geometry_msgs::msg::dds_::Wrench_"):
    force: Vector3
    torque: Vector3


@dataclass
@annotate.final
class WrenchStamped(IdlStruct, typename="geometry_msgs::msg::dds_::WrenchStamped_"):
    header: Header
    wrench: Wrench


def main():
    topic, count = sys.argv[1], int(sys.argv[2])
    fz = float(sys.argv[3]) if len(sys.argv) > 3 else None
    dp = DomainParticipant(0)
    tp = Topic(dp, "rt" + topic, WrenchStamped)
    w = DataWriter(dp, tp, qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1)))
    for i in range(count):
        ns = time.time_ns()
        w.write(
            WrenchStamped(
                Header(Time(ns // 1_000_000_000, ns % 1_000_000_000), "ft"),
                Wrench(
                    Vector3(0.0 if fz is not None else float(i), 0.0, -20.0 if fz is None else fz),
                    Vector3(0.0, 0.0, 0.0),
                ),
            )
        )
        time.sleep(0.02)


if __name__ == "__main__":
    main()
