"""The first-answer gate the client and the rate limiter share: one at a time until an answer, then all."""

from __future__ import annotations

import asyncio

from mapgpt_cli.llm.first_answer import FirstAnswerGate


def test_one_caller_at_a_time_until_the_gate_opens_then_the_waiting_go_through() -> None:
    gate = FirstAnswerGate()
    inside: list[int] = []
    most = 0
    went_alone: list[bool] = []

    async def request(answers: bool) -> None:
        nonlocal most
        async with gate.turn() as alone:
            went_alone.append(alone)
            inside.append(1)
            most = max(most, len(inside))
            await asyncio.sleep(0.01)
            if alone and answers:
                gate.open()
            inside.pop()

    async def main() -> None:
        # the first request is refused (no answer): the second goes alone too, and its answer opens the gate
        await asyncio.gather(request(False), request(True), request(True), request(True))

    asyncio.run(main())
    assert most == 1
    assert went_alone == [True, True, False, False]


def test_an_open_gate_lets_every_caller_in_at_once_and_gives_all_slots() -> None:
    gate = FirstAnswerGate()
    assert gate.slots(8) == 1
    gate.open()
    assert gate.slots(8) == 8

    async def count() -> int:
        async with gate.turn() as alone:
            return int(alone)

    async def main() -> list[int]:
        return list(await asyncio.gather(*(count() for _ in range(5))))

    assert asyncio.run(main()) == [0] * 5


def test_a_closed_gate_serves_a_later_event_loop() -> None:
    gate = FirstAnswerGate()

    async def once() -> bool:
        async with gate.turn() as alone:
            return alone

    assert asyncio.run(once()) and asyncio.run(once())  # a new loop, a fresh lock, still closed
