"""The controller, written like MCU firmware (see docs/conventions.md)."""
