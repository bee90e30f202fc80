"""The HTML pages of a report folder beside the notebook exports: a Markdown file as a page (summary.html, a
comparison's compare.html), the bar that links a page back to its index, and :func:`page_problems`, the check
that every page names itself, declares UTF-8, links back to the index and needs no network."""
from __future__ import annotations

import html
from html.parser import HTMLParser
from pathlib import Path

INDEX = "index.html"  # per report folder: links the summary, every report and every figure
NO_ICON = '<link rel="icon" href="data:,">'  # no favicon request: offline, a page asks the network for nothing
NOTEBOOK_CSS = "notebook.css"  # per report folder: the lab style sheet every notebook page links (one copy)
SUMMARY = "summary.md"  # per report folder: every notebook's figures and claims
SUMMARY_HTML = "summary.html"  # the same, rendered for a browser (UTF-8)

PAGE_STYLE = (".qrl-nav{font-family:sans-serif;font-size:90%;margin:0 0 1em 0;padding:0.4em 0;"
              "border-bottom:1px solid #ddd}.qrl-nav a{margin-right:1em}"
              ".jp-RenderedHTMLCommon td,.jp-RenderedHTMLCommon th,.jp-RenderedHTMLCommon tr"
              "{text-align:left !important;vertical-align:top}")


def page_nav(name: str, index: str = INDEX) -> str:
    """The bar at the top of a report page: back to the index, then the summary (reproduce writes both)."""
    links = [f'<a href="{index}">&larr; all reports ({index})</a>']
    if index == INDEX:
        links.append(f'<a href="{SUMMARY_HTML}">every claim with its numbers ({SUMMARY_HTML})</a>')
    return f'<nav class="qrl-nav">{"".join(links)} <b>{html.escape(name)}</b></nav>'


MARKDOWN_STYLE = ("body{font-family:sans-serif;max-width:80em;margin:1.5em auto;padding:0 1em;color:#222;"
                  "line-height:1.4}table{border-collapse:collapse;font-size:90%;margin:0.5em 0 1.5em}"
                  "th,td{border:1px solid #ccc;padding:0.25em 0.5em;text-align:left;vertical-align:top}"
                  "th{background:#f4f4f4}img{max-width:100%;border:1px solid #ddd}code{font-size:95%}"
                  "pre{background:#f8f8f8;padding:0.5em;overflow-x:auto}")


def markdown_page(title: str, text: str, nav: str) -> str:
    """A Markdown file as a self-contained HTML page in UTF-8 (tables, left-aligned), with ``nav`` on top:
    what summary.md and a comparison's compare.md are in a browser. mistune is nbconvert's own renderer."""
    import mistune  # 0.2 s, not in study claims or the notebooks: only when a page is written

    body = mistune.create_markdown(escape=False, plugins=["table", "strikethrough"])(text)
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f'<meta name="viewport" content="width=device-width, initial-scale=1.0">{NO_ICON}'
            f"<title>{html.escape(title)}</title><style>{MARKDOWN_STYLE}{PAGE_STYLE}</style></head>"
            f"<body>{nav}\n{body}</body></html>\n")


PAGE_BYTES = 2_000_000  # the most one page of a report (HTML or executed notebook) may weigh
# The most a report folder may weigh, digests included: reports/paper is 57 MB, of it 44 MB of digests, the
# per-agent curves every figure and verdict is drawn from (docs/commands.md#weight).
REPORT_BYTES = 60_000_000


class _Page(HTMLParser):
    """What :func:`page_problems` reads of a page: its charset, title, links and the scripts it loads."""

    def __init__(self):
        super().__init__()
        self.charset, self.title, self.links, self.scripts, self._in_title = None, "", [], [], False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "meta" and a.get("charset"):
            self.charset = a["charset"].lower()
        elif tag == "title":
            self._in_title = True
        elif tag == "a" and a.get("href"):
            self.links.append(a["href"])
        elif tag == "script" and a.get("src"):
            self.scripts.append(a["src"])
        elif tag == "link" and a.get("href") and "stylesheet" in (a.get("rel") or ""):
            self.scripts.append(a["href"])

    def handle_endtag(self, tag):
        self._in_title = self._in_title and tag != "title"

    def handle_data(self, data):
        if self._in_title:
            self.title += data


def page_problems(folder: Path) -> list[str]:
    """What is wrong with the HTML pages of a report folder, one line each (none: []): each declares UTF-8,
    has a title naming its page (a notebook page its notebook), links back to index.html (but the index),
    loads no script or style sheet from the network, and weighs at most PAGE_BYTES."""
    problems = []
    for page in sorted(Path(folder).glob("*.html")):
        parsed = _Page()
        parsed.feed(page.read_text(encoding="utf-8"))
        name = page.stem
        if parsed.charset != "utf-8":
            problems.append(f"{page.name}: charset {parsed.charset or 'not declared'}, not utf-8")
        if page.name != INDEX and name not in parsed.title:
            problems.append(f"{page.name}: title {parsed.title.strip()!r} does not name {name}")
        if page.name != INDEX and not any(link.split("#")[0].split("/")[-1] == INDEX for link in parsed.links):
            problems.append(f"{page.name}: no link back to {INDEX}")
        remote = [s for s in parsed.scripts if "//" in s.split("?")[0] or s.startswith(("http:", "https:"))]
        if remote:
            problems.append(f"{page.name}: loads from the network: {', '.join(remote)}")
        absent = [s for s in parsed.scripts if s not in remote and not s.startswith("data:")
                  and not (page.parent / s.split("?")[0]).is_file()]
        if absent:
            problems.append(f"{page.name}: links {', '.join(absent)}, which is not in {Path(folder).name}/")
        if page.stat().st_size > PAGE_BYTES:
            problems.append(f"{page.name}: {page.stat().st_size / 1e6:.1f} MB, over {PAGE_BYTES / 1e6:.0f} MB")
    return problems


def weight(folder: Path) -> dict[str, int]:
    """Bytes of a report folder by part: ``digests``, ``figures``, ``pages`` (HTML), ``notebooks`` (.ipynb), ``other``
    and ``total``."""
    parts = dict.fromkeys(("digests", "figures", "pages", "notebooks", "other"), 0)
    for path in Path(folder).rglob("*"):
        if path.is_file():
            top = path.relative_to(folder).parts[0]
            part = top if top in ("digests", "figures") else {".html": "pages", ".ipynb": "notebooks"}.get(
                path.suffix, "other")
            parts[part] += path.stat().st_size
    return {**parts, "total": sum(parts.values())}


def weight_problems(folder: Path) -> list[str]:
    """What is over the weight budget in a report folder, one line each: the folder over REPORT_BYTES (with its
    parts), an HTML page or executed notebook over PAGE_BYTES."""
    parts = weight(folder)
    problems = [f"{Path(folder).name}/: {parts['total'] / 1e6:.1f} MB, over {REPORT_BYTES / 1e6:.0f} MB ("
                + ", ".join(f"{k} {v / 1e6:.1f}" for k, v in parts.items() if k != "total") + ")"] \
        if parts["total"] > REPORT_BYTES else []
    problems += [f"{p.name}: {p.stat().st_size / 1e6:.1f} MB, over {PAGE_BYTES / 1e6:.0f} MB"
                 for p in sorted([*Path(folder).glob("*.html"), *Path(folder).glob("*.ipynb")])
                 if p.stat().st_size > PAGE_BYTES]
    return problems
