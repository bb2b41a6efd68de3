"""The shortened software-WebGL notice on a viser without the internals it uses (review 16 D4):
it skips itself, and the viewer keeps viser's own notice instead of failing."""

from __future__ import annotations

import pytest

pytest.importorskip("viser")


class _Server:
    def __init__(self):
        self.handlers = []

    def on_client_connect(self, fn):
        self.handlers.append(fn)
        return fn


def test_an_older_visers_messages_skip_the_notice(monkeypatch):
    import viser._messages as M

    from gentlegrasp._viewer.scene import shorten_software_notice

    monkeypatch.delattr(M, "NotificationProps")
    server = _Server()
    shorten_software_notice(server)  # used to raise AttributeError
    assert server.handlers == []


def test_a_client_without_the_websocket_internal_is_left_alone():
    from gentlegrasp._viewer.scene import shorten_software_notice

    server = _Server()
    shorten_software_notice(server)
    assert len(server.handlers) == 1
    server.handlers[0](object())  # no _websock_connection: no error
