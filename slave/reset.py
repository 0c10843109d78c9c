"""*Reset pose*: put the robot back at its start pose, at rest, when a master asks.

A master asks with a ``get`` on ``teleop/<robot>/reset`` (a :class:`~common.messages.Reset`);
the slave answers with a :class:`~common.messages.ResetReply`. Zenoh runs the queryable's
callback on its own threads, but only the loop thread may touch the robot, so the callback
hands the request to a :class:`ResetDesk` and waits; the loop serves the desk once per tick
(:meth:`ResetDesk.serve`) and the callback replies with what it did.

The rules (:func:`refusal`): the asking session must hold control, or nobody may; the robot
must not be driving (the deadman released) and must be at rest. A reset never moves a robot
that someone is driving.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

_log = logging.getLogger("slave")

REST_V = 0.01
"""Fastest forward speed [m/s] of a robot that counts as at rest for a reset."""
REST_W = 0.05
"""Fastest turn rate [rad/s] of a robot that counts as at rest for a reset."""
WAIT_S = 0.5
"""How long the queryable's callback waits for the loop [s] (it serves every tick)."""


def refusal(session: str, controller: str, driving: bool, v: float, w: float) -> str:
    """Why master ``session`` may not reset the robot now ("" if it may).

    ``controller`` is the session holding control ("" if none), ``driving`` whether its
    commands drive the robot this tick (enabled and accepted), ``v`` [m/s] and ``w`` [rad/s]
    the robot's speeds.
    """
    if controller and controller != session:
        return f"robot controlled by master session {controller}"
    if driving:
        return "robot driving: release the deadman first"
    if abs(v) > REST_V or abs(w) > REST_W:
        return f"robot still moving ({v:.2f} m/s, {w:.2f} rad/s): wait until it stops"
    return ""


@dataclass
class _Request:
    session: str
    answered: threading.Event = field(default_factory=threading.Event)
    reason: str = "slave loop did not answer"
    done: bool = False


class ResetDesk:
    """Reset requests from Zenoh's threads to the loop thread, and the answers back."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._pending: list[_Request] = []

    @property
    def pending(self) -> bool:
        """Whether a request waits for the loop (an unlocked read: one missed now is served
        at the next tick)."""
        return bool(self._pending)

    def ask(self, session: str, timeout: float = WAIT_S) -> tuple[bool, str]:
        """(done, reason) for a reset asked by ``session``; blocks until the loop answered
        (callback thread), at most ``timeout`` [s]."""
        req = _Request(session)
        with self._lock:
            self._pending.append(req)
        if not req.answered.wait(timeout):
            with self._lock:
                if req in self._pending:
                    self._pending.remove(req)
                    return False, f"slave loop did not answer within {timeout:g} s"
            req.answered.wait()  # taken by the loop just now: its answer is a moment away
        return req.done, req.reason

    def serve(self, handle: Callable[[str], str]) -> None:
        """Loop thread, once per tick: ``handle(session)`` each pending request; it resets
        the robot and returns "" or returns why not."""
        if not self.pending:
            return
        with self._lock:
            pending, self._pending = self._pending, []
        for req in pending:
            try:
                req.reason = handle(req.session)
                req.done = not req.reason
            except Exception as exc:  # a failed reset must not end the robot's loop
                _log.exception("reset pose failed")
                req.reason = f"reset failed on the slave: {exc}"
            finally:
                req.answered.set()
