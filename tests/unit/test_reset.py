"""Reset pose on the slave: who may, when, and the hand-off from Zenoh's threads to the loop."""

from __future__ import annotations

import threading
from collections.abc import Callable

import pytest

from slave.reset import REST_V, REST_W, ResetDesk, refusal


def test_the_controller_may_reset_a_robot_at_rest() -> None:
    assert refusal("a", "a", False, 0.0, 0.0) == ""


def test_anyone_may_reset_when_nobody_holds_control() -> None:
    assert refusal("b", "", False, 0.0, 0.0) == ""


def test_another_session_may_not() -> None:
    assert "controlled by master session a" in refusal("b", "a", False, 0.0, 0.0)


def test_not_while_driving_even_for_the_controller() -> None:
    assert "release the deadman" in refusal("a", "a", True, 0.0, 0.0)


@pytest.mark.parametrize("v, w", [(2 * REST_V, 0.0), (-2 * REST_V, 0.0), (0.0, 2 * REST_W)])
def test_not_while_still_moving(v: float, w: float) -> None:
    assert "still moving" in refusal("a", "a", False, v, w)


def ask_and_serve(handle: Callable[[str], str]) -> list[tuple[bool, str]]:
    """Ask as Zenoh's thread does, serve with ``handle`` as the loop does; the answers."""
    desk = ResetDesk()
    answers: list[tuple[bool, str]] = []
    t = threading.Thread(target=lambda: answers.append(desk.ask("s1", timeout=5.0)))
    t.start()
    while not desk.pending:  # the asking thread has queued its request
        threading.Event().wait(0.001)
    desk.serve(handle)
    t.join(timeout=5.0)
    return answers


def test_the_loop_answers_a_request_asked_from_another_thread() -> None:
    asked: list[str] = []

    def handle(session: str) -> str:
        asked.append(session)
        return ""

    assert ask_and_serve(handle) == [(True, "")] and asked == ["s1"]


def test_a_refusal_travels_back_with_its_reason() -> None:
    assert ask_and_serve(lambda session: "robot driving") == [(False, "robot driving")]


def test_a_loop_that_does_not_serve_gives_a_timeout_and_forgets_the_request() -> None:
    desk = ResetDesk()
    done, reason = desk.ask("s1", timeout=0.01)
    assert not done and "did not answer" in reason
    assert not desk.pending  # a late loop must not reset for a request already answered


def test_a_failing_reset_is_answered_and_does_not_raise_into_the_loop() -> None:
    def boom(session: str) -> str:
        raise RuntimeError("map gone")

    answers = ask_and_serve(boom)
    assert answers and not answers[0][0] and "map gone" in answers[0][1]
