"""The world process's options (``rasteirinho world`` flags), apart from ``world.runtime``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from comms import session

MODES = ("lockstep", "realtime")


@dataclass(frozen=True)
class WorldOptions:
    run: str
    listen: str  # Zenoh endpoint, e.g. tcp/127.0.0.1:7447
    speed: float | None = None  # sim seconds per wall second; None = as fast as the lockstep allows
    result: Path | None = None
    lockstep_timeout: float = 2.0  # [s] wall time to wait for a command before counting it late
    hold_limit: float = 1.0  # [s] sim time a stalled agent's last command is held before it is stopped
    join_timeout: float | None = None  # [s] wall time to wait for every agent; None: scaled (world.join)
    # [s] wall time the run goes on once every agent not done is down (crashed or rejoining), for
    # one to come back, as after a link down between hosts; 0: the run ends at once
    rejoin_wait: float = 0.0
    multicast: bool = False
    zenoh_config: str | None = None
    access: str | None = None  # JSON overlay with the user dictionary and ACL (``run --secure``)
    observers: int = 0  # viewer bridges to wait for (alive/viewer/*) before the first tick
    mode: str = "lockstep"  # or "realtime": free-running on the wall clock, peer traffic over UDP

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode {self.mode!r}: expected one of {', '.join(MODES)}")
        if self.realtime and self.speed is None:
            raise ValueError("realtime mode runs on the wall clock: give a speed factor, not max")

    @property
    def realtime(self) -> bool:
        return self.mode == "realtime"

    @property
    def endpoints(self) -> list[str]:
        """Where the world listens: ``listen``, plus its UDP twin in realtime mode."""
        return [self.listen, session.as_udp(self.listen)] if self.realtime else [self.listen]
