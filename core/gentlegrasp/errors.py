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
    """SIGTERM (or SIGHUP), raised in the main thread where the process must clean up before
    it goes: a half-built output folder is removed, the ``--ray`` driver ends its actors and its
    local Ray. Not an :class:`Exception`, so no ``except Exception`` swallows it, and not a
    ``KeyboardInterrupt``, which click reports as "aborted". The console entry point prints
    ``terminated`` and exits with 128 + the signal (143 for SIGTERM)."""

    def __init__(self, signum: int = 15) -> None:
        super().__init__(signum)
        self.signum = signum
        self.exit_code = 128 + signum
