"""Outgoing side of a Zenoh link, optionally through the delay shim.

Each daemon publishes through a :class:`Link`; with the shim off (the default)
``put`` goes straight to Zenoh. With it on, payloads wait in the shim and ``pump`` (called
once per loop tick) releases those that are due — so delay, jitter and loss are added on the
sender's side, and the receiver's watchdogs and RTT measurement see them as a real network
would.
"""

from __future__ import annotations

import dataclasses
from typing import Protocol

from common.config import param, validate
from common.delay_shim import DelayShim


class Putter(Protocol):
    def put(self, payload: bytes) -> None: ...


@dataclasses.dataclass(frozen=True, slots=True)
class ShimParams:
    """Delay shim settings of one side (off by default)."""

    delay_ms: float = param(0.0, 0.0, 60_000.0, doc="constant one-way delay added [ms]")
    jitter_ms: float = param(0.0, 0.0, 60_000.0, doc="uniform jitter ± [ms]")
    loss: float = param(0.0, 0.0, 1.0, doc="packet loss probability [1]")
    seed: int = param(0, 0, 2**31, doc="seed of the shim's random stream")
    keep_order: bool = True

    def __post_init__(self) -> None:
        validate(self, "shim.")

    def make(self) -> DelayShim[tuple[Putter, bytes]]:
        return DelayShim(
            self.delay_ms / 1000.0,
            self.jitter_ms / 1000.0,
            self.loss,
            self.seed,
            keep_order=self.keep_order,
        )


class Link:
    """The outgoing side of one daemon: every put passes one shared :class:`DelayShim`.

    One shim for all of a side's streams keeps their relative order (a state is not
    overtaken by a later feedback unless ``keep_order`` is off) and gives one loss process.
    """

    def __init__(self, shim: DelayShim[tuple[Putter, bytes]] | None = None) -> None:
        self.shim = shim if shim is not None and shim.enabled else None

    def put(self, publisher: Putter, payload: bytes, now: float) -> None:
        """Send ``payload`` on ``publisher`` now, or when the shim releases it."""
        if self.shim is None:
            publisher.put(payload)
        else:
            self.shim.push((publisher, payload), now)

    def pump(self, now: float) -> None:
        """Release what the shim holds that is due at ``now`` (s); call once per tick."""
        if self.shim is not None:
            for publisher, payload in self.shim.pop_ready(now):
                publisher.put(payload)
