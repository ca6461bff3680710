"""Orchestration of the ETWRV controller and plant emulator: scenarios, runs, metrics, CLI."""

__version__ = "0.1.0"
