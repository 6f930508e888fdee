"""The ``vunet-gym`` command line (:func:`main`)."""

from vunet_gym.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
