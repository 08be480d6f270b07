"""bag_play BAG: publish a recorded bag's topics again at their recorded timing (like `ros2 bag play`).

For installs without `ros2 bag` (pip-only, this project's venv): feed a recorded run to a fresh
supervisor, a lab's own node, Foxglove. Messages go out as recorded (raw CDR, no decode) in
log-time order over every file of a split bag, each topic with the QoS its publisher offered
(recorded in the bag), so latched topics (tables, model) latch again for late joiners.

    bag_play bags/run_20260101_120000                        # recorded timing
    bag_play BAG --rate 10 --clock                            # 10x, and /clock from the bag time
    bag_play BAG --topics /flow /period_start /model          # only these
    bag_play BAG --remap /flow:=/replay/flow --loop
    bag_play BAG --start-offset 3600                          # skip the first hour

Bag time -> wall time: a message logged at t is published at start + (t - t0 - offset) / rate.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from ..bag.mcap_bag import read_info, read_messages

DURABILITY = {"transient_local": "TRANSIENT_LOCAL", "volatile": "VOLATILE"}
RELIABILITY = {"reliable": "RELIABLE", "best_effort": "BEST_EFFORT"}


class PlayError(ValueError):
    """A bad bag or option: named, with what is allowed."""


def topic_qos(recorded: list[dict[str, Any]]):
    """The QoS to publish with: the recorded offered profile (reliable, volatile, depth 100
    when the bag has none)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    profile = recorded[0] if recorded else {}
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=max(int(profile.get("depth", 100) or 100), 1),
        reliability=getattr(ReliabilityPolicy, RELIABILITY.get(str(profile.get("reliability")), "RELIABLE")),
        durability=getattr(DurabilityPolicy, DURABILITY.get(str(profile.get("durability")), "VOLATILE")),
    )


def bag_topics(bag: Path, chosen: list[str] | None, excluded: list[str]) -> dict[str, tuple[str, list]]:
    """Recorded topic -> (type, offered QoS profiles), filtered; refuses a topic not in the bag."""
    info = read_info(bag)
    listed = [t["topic_metadata"] for t in info.get("topics_with_message_count", [])]
    topics = {t["name"]: (t["type"], t.get("offered_qos_profiles") or []) for t in listed}
    unknown = [t for t in (chosen or []) + excluded if t not in topics]
    if unknown:
        raise PlayError(f"--topics/--exclude-topics: {unknown} not in {bag}; it has {sorted(topics)}")
    return {t: v for t, v in topics.items() if (not chosen or t in chosen) and t not in excluded}


def message_class(msgtype: str):
    """The generated Python class of e.g. 'std_msgs/msg/Float64' (its publisher needs the type)."""
    import importlib

    package, kind, name = [*msgtype.split("/"), "", ""][:3]
    try:
        return getattr(importlib.import_module(f"{package}.{kind}"), name)
    except (AttributeError, ModuleNotFoundError, ValueError) as exc:
        raise PlayError(f"type {msgtype}: not installed here ({exc})") from None


class Player:
    """Publishes a bag's messages at their recorded timing (see module docstring)."""

    def __init__(self, node, bag: Path, args: argparse.Namespace):
        from rosgraph_msgs.msg import Clock

        self.node, self.bag, self.args = node, bag, args
        self.topics = bag_topics(bag, args.topics, args.exclude_topics)
        self.publishers = {
            name: node.create_publisher(message_class(msgtype), name, topic_qos(qos))
            for name, (msgtype, qos) in self.topics.items()
        }
        self.clock_pub = node.create_publisher(Clock, "/clock", 10) if args.clock else None
        self.clock_period_s = 1.0 / args.clock if args.clock else None
        self.published = 0

    def wait_for_subscribers(self, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if all(p.get_subscription_count() > 0 for p in self.publishers.values()):
                return True
            time.sleep(0.05)
        return False

    def _publish_clock(self, bag_ns: int) -> None:
        from builtin_interfaces.msg import Time
        from rosgraph_msgs.msg import Clock

        self.clock_pub.publish(Clock(clock=Time(sec=bag_ns // 10**9, nanosec=bag_ns % 10**9)))

    def _wait_until(self, wall_s: float, bag_at) -> None:
        """Sleep until wall_s; with --clock publish the bag time every clock period meanwhile."""
        while True:
            now = time.monotonic()
            if self.clock_pub is not None:
                self._publish_clock(bag_at(now))
            if now >= wall_s:
                return
            time.sleep(min(wall_s - now, self.clock_period_s or wall_s - now))

    def play_once(self) -> int:
        """One pass over the bag; returns the messages published."""
        rate = self.args.rate
        first_ns: int | None = None
        start_wall = 0.0
        offset_ns = round(self.args.start_offset * 1e9)
        count = 0
        for topic, log_ns, data in read_messages(self.bag):
            if first_ns is None:
                first_ns = log_ns
                start_wall = time.monotonic()
            if log_ns - first_ns < offset_ns or topic not in self.publishers:
                continue
            due = start_wall + (log_ns - first_ns - offset_ns) / 1e9 / rate

            def bag_at(now: float, origin=first_ns + offset_ns, start=start_wall) -> int:
                return origin + round((now - start) * rate * 1e9)

            self._wait_until(due, bag_at)
            self.publishers[topic].publish(bytes(data))
            count += 1
        self.published += count
        return count


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bag_play",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[1:]),
    )
    parser.add_argument("bag", help="rosbag2 directory (MCAP, one or several files)")
    parser.add_argument("-r", "--rate", type=float, default=1.0, help="speed factor (default 1)")
    parser.add_argument("--clock", type=float, nargs="?", const=40.0, default=0.0, metavar="HZ",
                        help="publish /clock from the bag time at HZ (default 40 when given)")
    parser.add_argument("--topics", nargs="+", default=None, metavar="TOPIC", help="play only these")
    parser.add_argument("--exclude-topics", nargs="+", default=[], metavar="TOPIC", help="do not play these")
    parser.add_argument("--remap", nargs="+", default=[], metavar="FROM:=TO",
                        help="rename topics on the way out")
    parser.add_argument("-l", "--loop", action="store_true", help="play again from the start when done")
    parser.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                        help="skip the first S seconds of bag time")
    parser.add_argument("-d", "--delay", type=float, default=0.0, metavar="S", help="wait S s before playing")
    parser.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="S",
                        help="wait up to S s until every played topic has a subscriber")
    return parser


def check(args: argparse.Namespace) -> None:
    """Refuse options outside what playing means, naming the option and the allowed range."""
    if not 0.0 < args.rate <= 1e6:
        raise PlayError(f"--rate {args.rate}: allowed (0, 1e6]")
    if args.clock < 0.0 or args.clock > 10000.0:
        raise PlayError(f"--clock {args.clock}: allowed (0, 10000] Hz")
    if args.start_offset < 0.0:
        raise PlayError(f"--start-offset {args.start_offset}: allowed >= 0 s")
    for rule in args.remap:
        if ":=" not in rule or rule.startswith(":=") or rule.endswith(":="):
            raise PlayError(f"--remap {rule!r}: expected FROM:=TO")
    if not Path(args.bag).is_dir():
        raise PlayError(f"{args.bag}: not a bag directory")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `bag_play` console script."""
    args, ros_args = build_parser().parse_known_args(argv)
    try:
        check(args)
        import rclpy
        from rclpy.node import Node

        from ..ros_interface import default_to_loopback

        default_to_loopback()
        remaps = [item for rule in args.remap for item in ("-r", rule)]
        rclpy.init(args=["bag_play", *ros_args, *(["--ros-args", *remaps] if remaps else [])])
        node = Node("bag_play")
        try:
            player = Player(node, Path(args.bag), args)
            if args.wait_for_subscribers and not player.wait_for_subscribers(args.wait_for_subscribers):
                print(f"bag_play: not every topic has a subscriber after {args.wait_for_subscribers} s; "
                      f"playing anyway", file=sys.stderr)
            time.sleep(args.delay)
            while True:
                count = player.play_once()
                if not args.loop or count == 0:
                    break
            time.sleep(0.5)  # the last messages reach reliable readers before the writers go
            print(f"bag_play: {player.published} messages from {args.bag}", flush=True)
        finally:
            node.destroy_node()
            rclpy.try_shutdown()
    except (PlayError, FileNotFoundError) as exc:
        print(f"bag_play: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
