"""Errors that are the user's to fix: printed without a traceback, exit status 2."""

from __future__ import annotations


def a_or_an(phrase: str) -> str:
    """``phrase`` after its indefinite article: ``"an unknown item"``, ``"an OpenEXR file"``,
    ``"a train item"``; for messages whose noun is filled in (review 22: "a unknown item").
    By the first letter, with the usual English exceptions (``a uint8``, ``a user``, ``a one``)."""
    w = phrase.lstrip("'\"`").lower()
    vowel = w[:1] in ("a", "e", "i", "o", "u") and not w.startswith(
        ("one", "uni", "use", "usu", "utf", "uint", "eu")
    )
    return f"{'an' if vowel else 'a'} {phrase}"


class UserError(Exception):
    """A problem with the user's input (config, files, options). Message says what and where.
    Printed as one line; the exit status is 2 unless ``exit_code`` says otherwise (1 for a
    failure that is not the input's fault: a plugin's bug, a worker that died)."""

    exit_code = 2

    def __init__(self, *args: object, exit_code: int | None = None) -> None:
        super().__init__(*args)
        if exit_code is not None:
            self.exit_code = exit_code


class ConfigError(UserError):
    """An invalid configuration; the message names the file, key path, value and what is allowed."""


#: The hint an unknown ``--scorer`` / ``--estimator`` / ``--backend`` name ends with
#: (:func:`gentlegrasp.evaluation.parse_stage`); :func:`joined` gives it once, at the end.
YAML_HINT = "Or give a YAML file {type: NAME, ...options}."


def joined(errors: list[UserError], source: str = "") -> UserError:
    """One error for several inputs' ``errors`` (every stage's, not only the first's): their
    messages in one line, each after the first without a repeated ``SOURCE: ``, each without
    its trailing ``.`` before the ``; `` (review 39 D5: ``....;``), and :data:`YAML_HINT` once
    at the end where several carry it; exit status 2 where one is the input's fault, else 1 (a
    plugin's bad declaration)."""
    if len(errors) == 1:
        return errors[0]
    head = f"{source}: " if source else ""
    lines = [str(e) for e in errors]
    lines = [lines[0], *(x.removeprefix(head) if head else x for x in lines[1:])]
    hinted = sum(x.endswith(f" {YAML_HINT}") for x in lines) > 1
    if hinted:
        lines = [x.removesuffix(f" {YAML_HINT}") for x in lines]
    if hinted:  # the last part's own end, then the hint
        last = lines[-1].rstrip()
        lines[-1] = f"{last if last.endswith(('.', '?', '!')) else last + '.'} {YAML_HINT}"
    text = "; ".join([*(x.rstrip().removesuffix(".") for x in lines[:-1]), lines[-1]])
    user = [e for e in errors if e.exit_code == 2]
    return (type(user[0]) if user else type(errors[0]))(text, exit_code=2 if user else 1)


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


class StageError(UserError):
    """A stage (a plugin's object) failed or returned the wrong thing; the message names the
    stage, the registered name, the plugin and its distribution. ``exit_code`` is 2 when the
    cause looks like bad input (``ValueError``, ``OSError``, a user error) and 1 otherwise."""


class BackendFault(Exception):
    """Raised by a stage, in practice a sensor, where the *backend* it calls into failed:
    ``backend.render()`` raised (``cause``, the backend's exception) or returned the wrong
    thing (``cause`` None; ``message`` says what, e.g. ``render() returned NoneType, expected
    RenderOutput``). The core's stage calls (:class:`gentlegrasp.pipeline.StageCalls`) then
    name the backend and its plugin, not the sensor that called it (review 17: a backend's
    render() returning None was reported as the bundled ``sr305`` sensor's failure): a bad
    return exits 1, a raised ``cause`` by the rules of any stage exception."""

    def __init__(self, step: str, message: str = "", cause: BaseException | None = None) -> None:
        text = message or (f"{type(cause).__name__}: {cause}" if cause is not None else "failed")
        super().__init__(f"{step}: {text}")
        self.step, self.message, self.cause = step, message, cause
