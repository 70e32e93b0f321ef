"""The controller's parameters in Foxglove's Parameters panel, through the controller's own services (ROS layer).

A get from the app is answered from ``<controller>/list_parameters``, ``describe_parameters``
and ``get_parameters``; a set becomes one ``<controller>/set_parameters`` request, so the
controller validates and applies it exactly as for ``ros2 param set`` (its design checks, its
read-only safety limits, its rate limit) and its answer is the answer. The Foxglove Python
SDK reports a set only by the values it returns (the client sees the value it holds again)
and by status messages, which it sends to every client: a refusal is both, the status
carrying the controller's reason, and so is a set the controller did not answer (the status
says so and what the controller holds). Every set, accepted, refused or unanswered, is
logged with the client's address.

Right after discovery a request or its answer can be lost: ``service_is_ready()`` reports
this side's match, while the controller's side may not have matched this client's request
writer or response reader yet, and a volatile writer delivers nothing sent before the match.
So the reads (list, describe, get), which are idempotent, are sent again every ``RESEND_S``
until answered; a set is preceded by an empty ``set_parameters`` request (it changes nothing
and is answered at once), sent again the same way, whose answer proves both directions of
the set service matched; the set itself is then sent once: a resent set would derive and
swap the design a second time while the first may still be deriving (seconds on a loaded
machine).
"""
from __future__ import annotations

import logging
import math
import re
import threading
import time

from rcl_interfaces.msg import ParameterEvent, ParameterType
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters
from rclpy.parameter import Parameter as RosParameter
from rclpy.parameter import parameter_value_to_python

CALL_TIMEOUT_S = 5.0  #: longer than the controller's slowest answer (a derivation on a loaded machine)
SERVICE_WAIT_S = 2.0  #: for a service not discovered yet (the bridge waited for them at its start already)
RESEND_S = 0.5  #: an idempotent request unanswered this long is sent again (answers take ms; a loaded machine, 100s)
SDK_SERVER_LOGGER = "foxglove.websocket.server"  #: where the SDK logs "Registered client <address>"


class ParameterCallError(RuntimeError):
    """A parameter service of the controller that did not answer; the message says which and why."""


class ServiceMissing(ParameterCallError):
    """The controller's parameter service is not there at all (not running, another namespace or domain)."""


def call_resending(client, request, timeout: float, resend_after: float | None):
    """Send ``request`` on ``client`` and wait up to ``timeout`` s for the answer, sending it again
    every ``resend_after`` s meanwhile (None: sent once; resend only an idempotent request): a
    request or its answer can be lost right after discovery (see above). Returns (the answered
    future, or None, and how many times it was sent); a request given up on is forgotten, so a
    late answer to it is ignored. The client's node must be spun by an executor."""
    end = time.monotonic() + timeout
    sent = 0
    while True:
        done = threading.Event()
        future = client.call_async(request)
        sent += 1
        future.add_done_callback(lambda _, done=done: done.set())
        left = max(0.0, end - time.monotonic())
        if done.wait(min(resend_after, left) if resend_after else left):
            return future, sent
        client.remove_pending_request(future)
        if time.monotonic() >= end:
            return None, sent


class ClientAddresses(logging.Handler):
    """Client id → address, from the SDK's "Registered client <address>" log lines.

    The Python SDK's ``Client`` carries only its id. The SDK numbers clients 1, 2, ... in the
    order their handshakes complete (``ClientId::next()`` when the connection is accepted)
    and logs the registration right after, so the n-th registration is client n. Two
    clients finishing their handshakes in the same microsecond could be logged the other
    way round; on a loopback bridge every address is 127.0.0.1 anyway.
    """

    PATTERN = re.compile(r"Registered client (\S+)")

    def __init__(self):
        super().__init__(logging.INFO)
        self.by_id: dict[int, str] = {}
        self._lock = threading.Lock()

    def emit(self, record: logging.LogRecord) -> None:
        m = self.PATTERN.search(record.getMessage())
        if m:
            with self._lock:
                self.by_id[len(self.by_id) + 1] = m.group(1)

    def address(self, client_id: int) -> str:
        with self._lock:
            return self.by_id.get(client_id, "address unknown (the SDK's INFO log is off: FOXGLOVE_LOG_LEVEL?)")

    def install(self) -> None:
        logging.getLogger(SDK_SERVER_LOGGER).addHandler(self)


def to_foxglove(name: str, value, ros_type: int):
    """A foxglove.Parameter for one ROS parameter value (doubles keep their type on the wire);
    None for a value JSON cannot carry (a NaN double: the SDK would drop it anyway)."""
    import foxglove

    if ros_type == ParameterType.PARAMETER_DOUBLE:
        if not math.isfinite(value):
            return None
        return foxglove.Parameter(name, value=float(value), type=foxglove.ParameterType.Float64)
    if ros_type == ParameterType.PARAMETER_DOUBLE_ARRAY:
        return foxglove.Parameter(name, value=[float(v) for v in value], type=foxglove.ParameterType.Float64Array)
    if ros_type == ParameterType.PARAMETER_NOT_SET:
        return None
    return foxglove.Parameter(name, value=list(value) if isinstance(value, (list, tuple)) else value)


def to_ros(name: str, value, declared_type: int | None):
    """The rcl_interfaces Parameter of a value from the app: JSON has one number type, so a whole
    number for a declared double is that double (3 means 3.0); anything else keeps its own type
    and the controller judges it."""
    if declared_type == ParameterType.PARAMETER_DOUBLE and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    elif declared_type == ParameterType.PARAMETER_DOUBLE_ARRAY and isinstance(value, list):
        value = [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
    return RosParameter(name, value=value).to_parameter_msg()


class ControllerParameters:
    """The controller's parameter services seen from the bridge node (whose executor answers them)."""

    def __init__(self, node, controller: str):
        self.node, self.controller = node, controller
        self.types: dict[str, int] = {}  #: name → declared ParameterType, from describe_parameters
        self._list = node.create_client(ListParameters, f"{controller}/list_parameters")
        self._describe = node.create_client(DescribeParameters, f"{controller}/describe_parameters")
        self._get = node.create_client(GetParameters, f"{controller}/get_parameters")
        self._set = node.create_client(SetParameters, f"{controller}/set_parameters")

    def wait(self, timeout: float, stop: threading.Event) -> bool:
        """Wait up to ``timeout`` seconds (or until ``stop``) for the controller's parameter services
        (discovery takes seconds on a loaded machine); True when they are there."""
        end = time.monotonic() + timeout
        while not self.available():
            if time.monotonic() > end or stop.wait(0.1):
                return False
        return True

    def available(self) -> bool:
        """True when every parameter service of the controller has been discovered."""
        return all(c.service_is_ready() for c in (self._list, self._describe, self._get, self._set))

    def _call(self, client, request, resend: bool = True):
        """The controller's answer to ``request`` within CALL_TIMEOUT_S, the request sent again every
        RESEND_S meanwhile (``resend``: only for an idempotent one); ParameterCallError when the
        service is not there or nothing answered."""
        if not client.wait_for_service(timeout_sec=SERVICE_WAIT_S):
            raise ServiceMissing(f"{client.srv_name} is not available: is the controller running "
                                     f"(node {self.controller!r} in this namespace and ROS_DOMAIN_ID)?")
        future, sent = call_resending(client, request, CALL_TIMEOUT_S, RESEND_S if resend else None)
        if future is None:
            times = "once" if sent == 1 else f"{sent} times, every {RESEND_S:g} s"
            raise ParameterCallError(f"{client.srv_name} did not answer within {CALL_TIMEOUT_S:g} s (sent "
                                     f"{times}): is the controller busy or stuck, or the machine overloaded?")
        if sent > 1:  # a lost request or answer (seen right after discovery): worth knowing
            self.node.get_logger().info(f"{client.srv_name} answered the request sent {sent} times, every "
                                        f"{RESEND_S:g} s (an earlier one or its answer was lost)")
        if future.exception() is not None:
            raise ParameterCallError(f"{client.srv_name} failed: {future.exception()}")
        return future.result()

    def names(self) -> list[str]:
        """Every parameter the controller has declared (and their types, cached)."""
        names = sorted(self._call(self._list, ListParameters.Request()).result.names)
        unknown = [n for n in names if n not in self.types]
        if unknown:
            descs = self._call(self._describe, DescribeParameters.Request(names=unknown)).descriptors
            self.types.update({d.name: d.type for d in descs})
        return names

    def get(self, names: list[str]) -> list:
        """foxglove.Parameters of ``names`` (all of them when empty); undeclared names are left out."""
        declared = self.names()
        wanted = [n for n in (names or declared) if n in declared]
        if not wanted:
            return []
        values = self._call(self._get, GetParameters.Request(names=wanted)).values
        out = [to_foxglove(n, parameter_value_to_python(v), v.type) for n, v in zip(wanted, values)]
        return [p for p in out if p is not None]

    def set(self, changes: list[tuple[str, object]]) -> list[tuple[str, bool, str]]:
        """One set_parameters request; (name, accepted, reason) for each change, as the controller answered."""
        declared = self.names()  # and their types, for the conversion of JSON numbers
        request = SetParameters.Request(parameters=[to_ros(n, v, self.types.get(n)) for n, v in changes])
        self._call(self._set, SetParameters.Request())  # the empty probe: both directions matched
        results = self._call(self._set, request, resend=False).results
        return [(n, r.successful, r.reason if n in declared else f"{n} is not a parameter of {self.controller} "
                 f"({r.reason})") for (n, _), r in zip(changes, results)]

    def watch(self, on_change) -> None:
        """Call ``on_change(foxglove.Parameters)`` for every change of the controller's parameters
        (``/parameter_events``: a set from the app, from ``ros2 param set`` or from a tuner alike)."""
        fqn = self.controller if self.controller.startswith("/") else None

        def event(msg: ParameterEvent) -> None:
            node = fqn or self.node.resolve_service_name(self.controller)
            if msg.node != node:
                return
            out = [to_foxglove(p.name, parameter_value_to_python(p.value), p.value.type)
                   for p in msg.changed_parameters]
            out = [p for p in out if p is not None]
            if out:
                on_change(out)
        from rclpy.qos import qos_profile_parameter_events

        self.node.create_subscription(ParameterEvent, "/parameter_events", event, qos_profile_parameter_events)
