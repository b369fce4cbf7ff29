"""Two network namespaces joined by a veth pair, for tests of runs across hosts.

``Pair()`` makes namespaces ``<prefix>-w`` (the world's host, 10.231.0.1/24) and ``<prefix>-a``
(the agents' host, 10.231.0.2/24) with loopback up in each, joined by a veth pair whose two ends
both live in those namespaces: the root namespace is never joined to them, so no packet of a test
can leave them, and the tests contact only these two addresses. ``close()`` (or leaving the
``with`` block, also when the test fails) kills every process started through ``popen``, deletes
the nftables tables made through ``nft``, then both namespaces, which takes the veth with them.

Needs root and ``ip netns``; :func:`unavailable` says in one line why not, for ``pytest.skip``.
nftables (``nft``) is needed only by the loss tests: ``make netns-tools`` installs it.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import subprocess
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

WORLD_ADDR = "10.231.0.1"  # the world's host, inside namespace <prefix>-w
AGENTS_ADDR = "10.231.0.2"  # the agents' host, inside namespace <prefix>-a
PREFIX_LEN = 24


def unavailable(need_nft: bool = False) -> str | None:
    """Why namespace tests cannot run here (one line), or None when they can."""
    if os.geteuid() != 0:
        return "network namespace tests need root (ip netns add)"
    if shutil.which("ip") is None:
        return "network namespace tests need iproute2's `ip`"
    probe = f"rstprobe{secrets.token_hex(3)}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode != 0:
        return f"`ip netns add` is unavailable: {made.stderr.strip() or made.returncode}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    if need_nft and shutil.which("nft") is None:
        return "nftables' `nft` is not installed (make netns-tools)"
    return None


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


class Pair:
    """Namespaces ``world`` and ``agents`` joined by veth ``<tag>w`` <-> ``<tag>a``."""

    def __init__(self) -> None:
        tag = secrets.token_hex(3)
        self.world, self.agents = f"rstw{tag}", f"rsta{tag}"
        self.world_if, self.agents_if = f"rw{tag}", f"ra{tag}"  # interface names < 16 bytes
        self.procs: list[subprocess.Popen[bytes]] = []
        self.tables: list[tuple[str, str]] = []  # (namespace, table) made by nft()
        self._made: list[str] = []
        try:
            for ns in (self.world, self.agents):
                _ip("netns", "add", ns)
                self._made.append(ns)
                _ip("-n", ns, "link", "set", "lo", "up")
            # both ends are created inside the world's namespace and one is moved: never in root
            _ip(
                "-n", self.world, "link", "add", self.world_if, "type", "veth", "peer", "name", self.agents_if
            )
            _ip("-n", self.world, "link", "set", self.agents_if, "netns", self.agents)
            for ns, dev, addr in (
                (self.world, self.world_if, WORLD_ADDR),
                (self.agents, self.agents_if, AGENTS_ADDR),
            ):
                _ip("-n", ns, "addr", "add", f"{addr}/{PREFIX_LEN}", "dev", dev)
                _ip("-n", ns, "link", "set", dev, "up")
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> Pair:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def exec_args(self, ns: str, args: Sequence[str]) -> list[str]:
        return ["ip", "netns", "exec", ns, *args]

    def popen(
        self,
        ns: str,
        args: Sequence[str],
        log: Path,
        stdout: int | None = None,
        env: dict[str, str] | None = None,
    ) -> subprocess.Popen[bytes]:
        """Start ``args`` inside ``ns`` in a process group of its own (killed by ``close``);
        stderr (and stdout unless given) goes to ``log``."""
        with open(log, "wb") as f:
            p = subprocess.Popen(
                self.exec_args(ns, args),
                stdout=stdout if stdout is not None else f,
                stderr=f,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
                env=env,
            )
        self.procs.append(p)
        return p

    def run(self, ns: str, args: Sequence[str], timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
        return subprocess.run(self.exec_args(ns, args), capture_output=True, text=True, timeout=timeout)

    def nft(self, ns: str, table: str, script: str) -> None:
        """Load an nftables ruleset defining ``inet <table>`` in ``ns`` (removed by ``close``)."""
        if (ns, table) not in self.tables:
            self.tables.append((ns, table))
        subprocess.run(
            self.exec_args(ns, ["nft", "-f", "-"]), input=script, check=True, capture_output=True, text=True
        )

    def nft_json(self, ns: str, table: str) -> str:
        return subprocess.run(
            self.exec_args(ns, ["nft", "-j", "list", "table", "inet", table]),
            check=True,
            capture_output=True,
            text=True,
        ).stdout

    def link(self, up: bool) -> None:
        """Take the veth link down (both ends) or bring it back up."""
        state = "up" if up else "down"
        _ip("-n", self.world, "link", "set", self.world_if, state)
        _ip("-n", self.agents, "link", "set", self.agents_if, state)

    def pids_in(self, ns: str) -> list[int]:
        """Every process whose network namespace is ``ns`` (``ip netns pids``)."""
        out = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True).stdout
        return [int(x) for x in out.split()]

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(p.pid, signal.SIGKILL)
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(5.0)
        for ns in self._made:  # anything else still in them (a grandchild that left its group)
            for pid in self.pids_in(ns):
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.kill(pid, signal.SIGKILL)
        for ns, table in self.tables:
            subprocess.run(self.exec_args(ns, ["nft", "delete", "table", "inet", table]), capture_output=True)
        self.tables.clear()
        for ns in self._made:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        self._made.clear()
