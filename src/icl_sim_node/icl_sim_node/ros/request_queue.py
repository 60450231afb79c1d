"""Service servers that answer every request: in order up to a bound, with "busy" beyond it.

rclpy takes one request per executor wake and answers it before it takes the next, so a burst
waits in the DDS reader's queue, and what overflows that queue is dropped without an answer (a
caller's ``call_async`` then waits forever: 2,000 concurrent calls got about 1,000 answers).

A :class:`QueuedService` answers each request one of two ways. While none waits, the executor
takes a request and it is carried out at once, as with a plain service. Then the server takes
the requests DDS holds itself, up to :data:`TAKE_PER_WAKE` per executor wake: each waits in the
queue (at most ``bound``; the service is out of the executor's wait set meanwhile, so the order
stays the order of arrival), or, the queue full, is answered at once with ``success=false`` and a
message starting with :data:`BUSY` (nothing was done). One waiting request is carried out per
wake, so Twists, plans and timers are served between them. The request reader keeps all
(:data:`SERVER_QOS`): DDS drops nothing while requests wait there to be taken.

A caller with many calls outstanding needs a response queue as deep (its client's QoS depth):
rclpy's default client keeps 10 responses, and answers that come faster than it takes them
push each other out at the caller; the project's clients use ``SERVICE_QOS`` (1,000).
"""
from __future__ import annotations

from collections import deque
from typing import Any, Callable

from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: The first word of the message of a request refused because the queue was full.
BUSY = "busy"
#: A server's QoS: reliable and keep-all, so no request is overwritten before the server takes it
#: (DDS's reliability holds back the senders instead).
SERVER_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: The most requests taken from DDS per executor wake, besides the one the executor takes: a wake's
#: work stays bounded, and busy answers go out at most this many per request carried out.
TAKE_PER_WAKE = 8
#: What carries out one request: ``(request, response) -> response``.
Handler = Callable[[Any, Any], Any]


class _QueueGroup(ReentrantCallbackGroup):
    """The callback group of a :class:`QueuedService`'s service: the executor takes a request only
    while none waits (else the queue takes them itself, in order)."""

    def __init__(self, queue: "QueuedService") -> None:
        super().__init__()
        self._queue = queue

    def can_execute(self, entity: Any) -> bool:
        return not self._queue.waiting and super().can_execute(entity)


class QueuedService:
    """A service of ``node`` whose requests wait in a queue of at most ``bound`` (see the module
    docstring). ``handle(request, response)`` fills in and returns the response of one request;
    the response type needs ``success`` and ``message`` (std_srvs SetBool and Trigger have them).
    """

    def __init__(self, node: Node, srv_type: type, name: str, handle: Handler, bound: int) -> None:
        if bound < 1:
            raise ValueError(f"a service queue holds at least 1 request, got {bound}")
        self.srv_type, self.handle, self.bound = srv_type, handle, bound
        self.refused = 0
        self.name = node.resolve_service_name(name)  # for messages
        self._waiting: deque[tuple[Any, Any]] = deque()  # (request, header) in arrival order
        self.service = node.create_service(srv_type, name, self._on_request, qos_profile=SERVER_QOS,
                                           callback_group=_QueueGroup(self))
        self._work = node.create_guard_condition(self._on_work)

    @property
    def waiting(self) -> int:
        """Requests taken and not yet answered."""
        return len(self._waiting)

    def busy_message(self) -> str:
        """The message of a refused request."""
        return (f"{BUSY}: {self.bound} requests are already waiting on {self.name}; nothing was done, "
                "call again later")

    def _on_request(self, request: Any, response: Any) -> Any:
        """The request the executor took (only while none waits): carried out at once; then up to
        :data:`TAKE_PER_WAKE` more are taken from DDS behind it."""
        response = self.handle(request, response)
        self._take_waiting()
        return response

    def _take_waiting(self) -> None:
        """Take up to :data:`TAKE_PER_WAKE` of the requests DDS holds: queue each, or answer it busy
        when the queue is full."""
        for _ in range(TAKE_PER_WAKE):
            with self.service.handle:
                taken = self.service.handle.service_take_request(self.srv_type.Request)
            if taken is None or taken[1] is None:
                break
            request, header = taken
            if len(self._waiting) >= self.bound:
                self.service.send_response(self._busy(self.srv_type.Response()), header)
            else:
                self._waiting.append((request, header))
        if self._waiting:
            self._work.trigger()

    def _on_work(self) -> None:
        """Carry out the oldest waiting request and answer it; take what arrived meanwhile."""
        if self._waiting:
            request, header = self._waiting.popleft()
            self.service.send_response(self.handle(request, self.srv_type.Response()), header)
        self._take_waiting()

    def _busy(self, response: Any) -> Any:
        self.refused += 1
        response.success = False
        response.message = self.busy_message()
        return response
