"""A node for test_interfaces: echoes every pulsatile_pump_interfaces message and serves Reidentify.

Each message type T arrives on `probe/T` and goes back unchanged on `echo/T`; the service
`reidentify` answers with the request's duration in its message. It runs in its own process,
so what comes back has been serialised, sent over DDS, decoded and serialised again.
"""

from __future__ import annotations

from pulsatile_pump.nodes.common import run_node
from rclpy.node import Node

import pulsatile_pump_interfaces.msg as pp_msg
from pulsatile_pump import ros_interface as ri
from pulsatile_pump_interfaces.srv import Reidentify

TYPES = ("FlowSamples", "DutySamples", "PeriodStart", "DutyTable", "PeriodMetrics", "ControllerState")


class InterfaceEcho(Node):
    def __init__(self) -> None:
        super().__init__("interface_echo")
        self.echo_pubs = {}
        for name in TYPES:
            msg_type = getattr(pp_msg, name)
            self.echo_pubs[name] = self.create_publisher(msg_type, f"echo/{name}", ri.STREAM_QOS)
            self.create_subscription(
                msg_type, f"probe/{name}", lambda msg, n=name: self.echo_pubs[n].publish(msg), ri.STREAM_QOS
            )
        self.create_service(Reidentify, "reidentify", self._reidentify)

    @staticmethod
    def _reidentify(request: Reidentify.Request, response: Reidentify.Response) -> Reidentify.Response:
        response.success = True
        response.message = repr(request.duration_s)
        response.model_yaml = "/**:\n  ros__parameters: {}\n"
        return response


def main() -> int:
    return run_node(InterfaceEcho)


if __name__ == "__main__":
    raise SystemExit(main())
