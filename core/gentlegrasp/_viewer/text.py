"""The viewer panel's text blocks as plain HTML instead of viser's markdown elements.

viser renders a markdown element with react-markdown (a remark / rehype pipeline per element);
on a cold page load in a fresh browser that code is compiled and run for the first time while
the scene's first frame waits. The panel's texts use three markdown features only (``**bold**``,
``` `code` ``` and ``"  \\n"`` line breaks), so they are converted here and sent as HTML
(``gui.add_html``: set as the element's inner HTML). Everything else is escaped, so a file or
scene name cannot inject markup.
"""

from __future__ import annotations

import html
import re
from typing import Any

_CODE = re.compile(r"`([^`]*)`")
_BOLD = re.compile(r"\*\*(.+?)\*\*", re.S)
_BREAK = re.compile(r" {2}\n|\n")
#: The block's style: the panel's font size and line height, with the markdown elements' padding.
STYLE = "font-size: 0.875em; line-height: 1.45; padding: 0 0.75em 0.5em; overflow-wrap: anywhere"


def markdown_html(text: str) -> str:
    """HTML of ``text`` in the panel's markdown subset: ``**bold**`` -> ``<b>``, `` `code` ``
    -> ``<code>`` (its content verbatim, escaped), a line ending in two spaces (or any newline)
    -> ``<br>``; every other character is HTML-escaped."""
    out, pos = [], 0
    for m in _CODE.finditer(text):
        out.append(_inline(text[pos : m.start()]))
        out.append(f"<code>{html.escape(m.group(1))}</code>")
        pos = m.end()
    out.append(_inline(text[pos:]))
    return f'<div style="{STYLE}">' + "".join(out) + "</div>"


def _inline(s: str) -> str:
    s = html.escape(s, quote=False)
    s = _BOLD.sub(r"<b>\1</b>", s)
    return _BREAK.sub("<br>", s)


class PanelText:
    """A text block of the panel: ``content`` is the markdown-subset text (what the viewer
    writes and the tests read); the element shows :func:`markdown_html` of it. Other
    attributes (``visible``, ``remove``) are the viser HTML handle's."""

    def __init__(self, gui: Any, content: str = "", **kwargs: Any) -> None:
        self._content = content
        self.handle = gui.add_html(markdown_html(content), **kwargs)

    @property
    def content(self) -> str:
        return self._content

    @content.setter
    def content(self, text: str) -> None:
        if text != self._content:
            self._content = text
            self.handle.content = markdown_html(text)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.handle, name)

    def __setattr__(self, name: str, value: Any) -> None:
        if name in ("_content", "handle", "content"):
            object.__setattr__(self, name, value)
        else:
            setattr(self.handle, name, value)
