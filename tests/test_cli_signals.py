"""The command's start-up: an interrupt is status 130 whatever exception it surfaces as."""

from __future__ import annotations

import argparse
import os
import signal

import pytest

import experiments.cli as cli


def _numpy_like_import(args: argparse.Namespace) -> int:
    """What numpy does when SIGINT lands inside its C import of datetime."""
    try:
        raise KeyboardInterrupt
    except KeyboardInterrupt:
        raise ImportError('PyCapsule_Import could not import module "datetime"') from None


def test_an_interrupt_inside_an_import_is_an_interrupt(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(cli, "cmd_scenarios", _numpy_like_import)
    assert cli.main(["scenarios"]) == 130
    assert capsys.readouterr().err.strip() == "rasteirinho: interrupted"


def test_a_signal_during_start_up_is_an_interrupt(monkeypatch: pytest.MonkeyPatch) -> None:
    def signalled(args: argparse.Namespace) -> int:
        os.kill(os.getpid(), signal.SIGTERM)  # the start-up handler raises in this frame
        raise AssertionError("not reached")

    before = signal.getsignal(signal.SIGTERM)
    monkeypatch.setattr(cli, "cmd_scenarios", signalled)
    assert cli.main(["scenarios"]) == 130
    assert signal.getsignal(signal.SIGTERM) is before  # handlers restored for the caller


def test_a_real_import_failure_is_not_hidden(monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(args: argparse.Namespace) -> int:
        raise ImportError("no module named 'numpy'")

    monkeypatch.setattr(cli, "cmd_scenarios", broken)
    with pytest.raises(ImportError):
        cli.main(["scenarios"])
