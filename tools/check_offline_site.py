"""Fail when a built documentation site would fetch anything from the network when viewed.

Usage: python tools/check_offline_site.py site

Looks at every HTML page for scripts, stylesheets, images, frames and media with an absolute (http:, https:) or
protocol-relative (//host) address, and at every CSS file for url(...) and @import of one. Plain links (<a href>)
are fine: they are only followed when clicked.
"""

from __future__ import annotations

import re
import sys
from html.parser import HTMLParser
from pathlib import Path

REMOTE = re.compile(r"^\s*(https?:)?//", re.IGNORECASE)
CSS_REMOTE = re.compile(r"(url\(\s*['\"]?|@import\s+['\"])\s*(https?:)?//", re.IGNORECASE)
#: (tag, attribute) pairs the browser loads by itself
LOADED = {
    ("script", "src"),
    ("link", "href"),
    ("img", "src"),
    ("iframe", "src"),
    ("source", "src"),
    ("video", "src"),
    ("audio", "src"),
    ("embed", "src"),
    ("object", "data"),
}


class _Loads(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.remote: list[str] = []

    def handle_starttag(self, tag, attrs):
        for name, value in attrs:
            if (tag, name) in LOADED and value and REMOTE.match(value):
                self.remote.append(f"<{tag} {name}={value}>")


def remote_resources(site: Path) -> list[str]:
    found = []
    for page in sorted(site.rglob("*.html")):
        parser = _Loads()
        parser.feed(page.read_text(errors="replace"))
        found += [f"{page.relative_to(site)}: {item}" for item in parser.remote]
    for sheet in sorted(site.rglob("*.css")):
        if CSS_REMOTE.search(sheet.read_text(errors="replace")):
            found.append(f"{sheet.relative_to(site)}: loads a remote url() or @import")
    return found


def main(argv: list[str]) -> int:
    if len(argv) != 1 or not Path(argv[0]).is_dir():
        print("usage: python tools/check_offline_site.py SITE_FOLDER", file=sys.stderr)
        return 2
    found = remote_resources(Path(argv[0]))
    for line in found:
        print(f"remote resource: {line}", file=sys.stderr)
    if found:
        return 1
    pages = len(list(Path(argv[0]).rglob("*.html")))
    print(f"{argv[0]}: {pages} pages, nothing loaded from the network")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
