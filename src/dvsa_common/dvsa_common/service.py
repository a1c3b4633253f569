"""One bounded service call for every dvsa node and tool: never an unbounded wait.

How to wait is the caller's: a tool that owns its executor spins it while waiting, a node's
worker thread sleeps while the executor spins elsewhere. Either passes ``wait(condition, timeout)``.
Keep one client per service for the node's life: a fresh client's first reply can be lost (its
reply reader may not be matched yet when ``service_is_ready`` already says yes).
"""
from __future__ import annotations

from typing import Any, Callable

Wait = Callable[[Callable[[], bool], float], bool]


class ServiceError(RuntimeError):
    """A service call that did not give a successful answer; the message says which and why."""


class ServiceUnavailable(ServiceError):
    """No server for the service within the timeout."""


class ServiceTimeout(ServiceError):
    """The server did not answer within the timeout."""


class ServiceRefused(ServiceError):
    """The server answered ``success = false``; ``reply`` is its answer."""

    def __init__(self, message: str, reply: Any) -> None:
        super().__init__(message)
        self.reply = reply


def call(client: Any, request: Any, timeout: float, wait: Wait, what: str | None = None,
         name: str | None = None) -> Any:
    """Call ``client`` with ``request``; return the reply or raise a :class:`ServiceError` subclass.

    Parameters
    ----------
    client : an rclpy service client (kept by the caller).
    request : the request message.
    timeout : wall seconds for the server to appear, then again for its answer.
    wait : ``wait(condition, timeout) -> bool``, True once ``condition()`` holds.
    what : how to name the call in errors (default: the service name).
    name : the service's full name for errors (default: the client's, which may be relative).
    """
    name = name or client.srv_name
    what = what or name
    if not wait(client.service_is_ready, timeout):
        raise ServiceUnavailable(f"{what}: service {name} not available within {timeout:g} s "
                                 "(is the node that serves it running on this ROS domain?)")
    future = client.call_async(request)
    try:
        answered = wait(future.done, timeout) or future.done()
    except BaseException:  # the caller's wait gave up its own way: leave no pending request behind
        client.remove_pending_request(future)
        raise
    if not answered:
        client.remove_pending_request(future)
        raise ServiceTimeout(f"{what}: service {name} did not answer within {timeout:g} s")
    reply = future.result()
    if reply is None:
        raise ServiceTimeout(f"{what}: service {name} gave no answer")
    if hasattr(reply, "success") and not reply.success:
        raise ServiceRefused(f"{what} failed: {name} answered: {reply.message}", reply)
    return reply
