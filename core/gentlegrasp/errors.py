"""Errors that are the user's to fix: printed without a traceback, exit status 2."""

from __future__ import annotations


class UserError(Exception):
    """A problem with the user's input (config, files, options). Message says what and where."""

    exit_code = 2


class ConfigError(UserError):
    """An invalid configuration; the message names the file, key path, value and what is allowed."""


class PluginError(Exception):
    """A plugin failed to import, register or validate."""


class Terminated(BaseException):
    """SIGTERM (or SIGHUP) arrived while an output folder was being built: raised in the main
    thread so that the half-built folder is removed; the CLI exits with 128 + the signal."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum
        self.exit_code = 128 + signum
