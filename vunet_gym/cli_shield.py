"""Shield subcommands of ``vunet-gym`` (eval-shield, train-rl, teleop, bench shield)."""

from __future__ import annotations

import argparse


def add_shield_commands(sub: argparse._SubParsersAction) -> None:
    """Register the shield subcommands (eval-shield, train-rl, teleop) on ``sub``."""
