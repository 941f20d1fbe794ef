"""`python -m course site`: the course as a static site, every chapter executed in full.

Each chapter notebook is copied to a scratch folder and run there from top to bottom in a fresh
kernel (nbclient), then exported with nbconvert's lab template to one HTML page with its
figures inside it. The pages, an index page and the MeshCat replays next to them make a site that
works from the file system with no network and no server:

- MeshCat: a static page cannot reach a chapter's live server, so each page shows recordings
  instead, as standalone MeshCat pages in an <iframe> where the notebook made them: every HTML
  file a cell writes (e.g. record_to_html's), the recording of a cell that calls
  ``PublishRecording`` and writes none, and, for a chapter that recorded nothing, its scene as it
  stood at the end. The dead localhost URL that StartMeshcat printed is replaced by a note (or by
  that last scene). An interactive loop that waits for MeshCat's "Stop" button (chapter 2's
  sliders) gets it pressed, as a reader would.
- Offline: the lab template's CDN scripts (require.js, MathJax, mermaid, the widgets' manager)
  are left out; its CSS is inlined already. The markdown's TeX is drawn here, by matplotlib's
  mathtext, as inline SVG images; what mathtext cannot draw stays as its TeX source.

A failing cell fails the build with the chapter's name, the cell's number and the error.
"""

import argparse
import base64
import contextlib
import functools
import html
import io
import os
import re
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CHAPTERS_DIR = REPO / "chapters"
# Generous: the full chapters run whole benchmarks in one cell.
CELL_TIMEOUT = 7200
# How long the reader looks at an interactive MeshCat loop before pressing its Stop button.
STOP_AFTER = 1.0
# A snapshot of the kernel's MeshCat, run in the chapter's kernel where the build needs one. The
# module's own Meshcat is the one StartMeshcat gave every cell of the chapter.
_SNAPSHOT_CODE = """\
def __course_site_snapshot(path):
    import pathlib
    from manipulation.visualization import RunningMeshcat
    meshcat = RunningMeshcat()
    if meshcat is not None:
        pathlib.Path(path).write_text(meshcat.StaticHtml(), encoding="utf-8")
__course_site_snapshot({path!r})
del __course_site_snapshot
"""
# A local MeshCat server's address, as StartMeshcat and Drake's log print it.
_LOCAL_URL = re.compile(
    r"https?://(?:localhost|127\.0\.0\.1|0\.0\.0\.0|\[::1\])(?::\d+)?[^\s'\"<>]*"
)
_MESHCAT_URL = re.compile(r"(?:Meshcat is at|Meshcat listening for connections at) (\S+)")
_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


class SiteBuildError(RuntimeError):
    """The site could not be built; the message names the chapter and the cell."""


# ----------------------------------------------------------------------------- chapters


def discover_chapters(chapters=None):
    """Returns the notebooks to build, in course order.

    ``chapters`` is None for every ``chapters/NN_*.ipynb``, or a list of names (``02_station``,
    ``02``, ``02_station.ipynb``) or paths to notebooks.
    """
    found = sorted(CHAPTERS_DIR.glob("[0-9][0-9]_*.ipynb"))
    # A chapter that exists only as its jupytext source is built from that.
    have = {p.stem for p in found}
    found += [p for p in sorted(CHAPTERS_DIR.glob("[0-9][0-9]_*.py")) if p.stem not in have]
    found.sort(key=lambda p: p.stem)
    if not chapters:
        if not found:
            raise SiteBuildError(f"no chapter notebooks in {CHAPTERS_DIR}")
        return found
    picked = []
    for name in chapters:
        path = Path(name)
        if path.suffix in (".ipynb", ".py") and path.exists():
            picked.append(path.resolve())
            continue
        stem = path.stem if path.suffix in (".ipynb", ".py") else str(name)
        match = [p for p in found if p.stem == stem or p.stem.split("_", 1)[0] == stem]
        if len(match) != 1:
            known = ", ".join(p.stem for p in found)
            raise SiteBuildError(f"no chapter {name!r} (the chapters are {known})")
        picked.append(match[0])
    return picked


def read_notebook(path):
    """The notebook at ``path`` (.ipynb, or a jupytext .py source)."""
    import nbformat

    path = Path(path)
    if path.suffix == ".py":
        import jupytext

        return jupytext.read(path)
    return nbformat.read(path, as_version=4)


def chapter_title(nb, default):
    """The text of the notebook's first markdown heading, else ``default``."""
    for cell in nb.cells:
        if cell.cell_type != "markdown":
            continue
        for line in cell.source.splitlines():
            heading = re.match(r"#+\s+(.*?)\s*#*\s*$", line)
            if heading:
                return heading.group(1)
    return default


# ----------------------------------------------------------------------------- execution


def kernel_env(short):
    """The chapter kernel's environment: full loops unless ``short``, single-threaded BLAS (as
    chapters/conftest.py), and Jupyter's own figure backend."""
    env = dict(os.environ)
    if short:
        env["MANIPULATION_SHORT"] = "1"
    else:
        env.pop("MANIPULATION_SHORT", None)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")
    # A backend set for the build's own process (Agg) would make plt.show() draw nothing.
    env.pop("MPLBACKEND", None)
    return env


class StopPresser(threading.Thread):
    """Connects to a chapter's MeshCat as a browser tab would and presses each "Stop" button
    the chapter adds, ``delay`` seconds after it appears: the reader ending an interactive loop
    (sliders, teleoperation) that would otherwise run until someone does."""

    def __init__(self, url, delay=STOP_AFTER):
        import websocket

        super().__init__(name="course-site-stop-presser", daemon=True)
        ws_url = url.replace("https://", "wss://").replace("http://", "ws://").rstrip("/") + "/"
        self._ws = websocket.create_connection(ws_url, timeout=30)
        self._ws.settimeout(None)
        self._delay = delay
        self.pressed = 0

    def run(self):
        import msgpack

        while True:
            try:
                message = self._ws.recv()
            except Exception:  # closed: the kernel (and its server) ended, or close() was called
                return
            # Scene messages can be megabytes; a control message is small and says so early.
            if (
                not isinstance(message, bytes)
                or len(message) > 4096
                or b"set_control" not in message
            ):
                continue
            try:
                data = msgpack.unpackb(message, raw=False, strict_map_key=False)
            except Exception:
                continue
            if (
                data.get("type") == "set_control"
                and data.get("name") == "Stop"
                and "'button'" in str(data.get("callback", ""))
            ):
                threading.Timer(self._delay, self._press).start()

    def _press(self):
        import msgpack

        with contextlib.suppress(Exception):
            self._ws.send_binary(msgpack.packb({"type": "button", "name": "Stop"}))
            self.pressed += 1

    def close(self):
        with contextlib.suppress(Exception):
            self._ws.shutdown()


def _html_files(root, skip):
    return {p: p.stat().st_mtime_ns for p in root.rglob("*.html") if skip not in p.parents}


def _cell_error(name, index, nb, error):
    cell = nb.cells[index]
    number = sum(1 for c in nb.cells[: index + 1] if c.cell_type == "code")
    first = next((line for line in cell.source.splitlines() if line.strip()), "")
    what = f"{getattr(error, 'ename', type(error).__name__)}: {getattr(error, 'evalue', error)}"
    trace = _ANSI.sub("", str(getattr(error, "traceback", "") or ""))
    trace = "\n".join(trace.strip().splitlines()[-15:])
    return SiteBuildError(
        f"chapter {name}: cell {index} (code cell {number}, starting `{first.strip()}`) "
        f"failed: {what}" + (f"\n{trace}" if trace else "")
    )


def _run_hidden(client, code, what):
    """Runs ``code`` in the chapter's kernel with no output and no history entry."""
    msg_id = client.kc.execute(code, silent=True, store_history=False)
    reply = client.wait_for_reply(msg_id)
    if reply is None or reply["content"]["status"] != "ok":
        content = reply["content"] if reply else {}
        raise SiteBuildError(f"{what} failed: {content.get('ename')}: {content.get('evalue')}")


def execute_chapter(nb, name, scratch, short, timeout=CELL_TIMEOUT):
    """Runs every cell of ``nb`` in a fresh kernel in ``scratch/chapters`` (the outputs go into
    ``nb``) and returns the MeshCat pages it made, as (cell index, file, how): ``written`` by the
    cell, the ``recording`` a cell published, or the chapter's last ``scene``, put at the cell
    that started MeshCat, if it recorded nothing."""
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError, CellTimeoutError, DeadKernelError

    workdir = scratch / "chapters"
    workdir.mkdir(parents=True)
    nbformat.write(nb, workdir / f"{name}.ipynb")  # the copy it runs as, never chapters/
    snapshots = scratch / "site-snapshots"
    snapshots.mkdir()
    client = NotebookClient(
        nb,
        timeout=timeout,
        startup_timeout=300,
        kernel_name="python3",
        resources={"metadata": {"path": str(workdir)}},
    )
    replays, meshcat_cell, presser = [], None, None
    try:
        with client.setup_kernel(env=kernel_env(short)):
            for index, cell in enumerate(nb.cells):
                if cell.cell_type != "code":
                    continue
                before = _html_files(scratch, snapshots)
                pressed = presser.pressed if presser else 0
                try:
                    client.execute_cell(cell, index, execution_count=client.code_cells_executed + 1)
                except (CellExecutionError, CellTimeoutError, DeadKernelError) as error:
                    raise _cell_error(name, index, nb, error) from None
                if presser and presser.pressed > pressed:
                    cell.outputs.append(
                        _html_output(
                            '<p class="site-meshcat-note">While this page was built, MeshCat\'s '
                            f"Stop button was pressed {STOP_AFTER:g} s after it appeared. In the "
                            "notebook, you press it yourself when you are done.</p>",
                            "(Stop was pressed by the site build.)",
                        )
                    )
                written = [
                    p for p, t in _html_files(scratch, snapshots).items() if before.get(p) != t
                ]
                replays += [(index, p, "written") for p in sorted(written)]
                if meshcat_cell is None:
                    url = _MESHCAT_URL.search(_output_text(cell))
                    if url:
                        meshcat_cell = index
                        # Without one, a loop waiting for Stop fails the build at the timeout.
                        with contextlib.suppress(Exception):
                            presser = StopPresser(url.group(1))
                            presser.start()
                if not written and "PublishRecording(" in cell.source:
                    path = snapshots / f"{name}_cell{index:02d}.html"
                    _run_hidden(
                        client,
                        _SNAPSHOT_CODE.format(path=str(path)),
                        f"chapter {name}: the MeshCat recording of cell {index}",
                    )
                    if path.exists():
                        replays.append((index, path, "recording"))
            if meshcat_cell is not None and not replays:
                path = snapshots / f"{name}_scene.html"
                _run_hidden(
                    client,
                    _SNAPSHOT_CODE.format(path=str(path)),
                    f"chapter {name}: its MeshCat scene at the end",
                )
                if path.exists():
                    replays.append((meshcat_cell, path, "scene"))
    finally:
        if presser is not None:
            presser.close()
    return replays


def _output_text(cell):
    parts = []
    for output in cell.get("outputs", []):
        if output.get("output_type") == "stream":
            parts.append(output.get("text", ""))
        else:
            parts.append(str(output.get("data", {}).get("text/plain", "")))
    return "".join(parts)


# ----------------------------------------------------------------------------- pages


def _replay_html(href, anchor, caption):
    href = html.escape(href, quote=True)
    return (
        f'<figure class="site-replay" id="{anchor}">'
        f'<iframe src="{href}" title="MeshCat replay" loading="lazy"></iframe>'
        f"<figcaption>{caption} A standalone MeshCat page: it plays with no server and no "
        f'network. <a href="{href}" target="_blank">Open it in its own tab</a>.</figcaption>'
        "</figure>"
    )


def _html_output(markup, text):
    import nbformat

    return nbformat.v4.new_output("display_data", data={"text/html": markup, "text/plain": text})


def place_replays(nb, replays, scratch, asset_dir):
    """Copies the replays into ``asset_dir`` and puts each in its cell's outputs; drops the
    dead localhost URLs and scratch paths from the outputs. Returns what it placed."""
    asset_dir.mkdir(parents=True, exist_ok=True)
    placed, used = [], set()
    for index, path, how in replays:
        target = path.name if path.name not in used else f"{path.stem}_cell{index:02d}.html"
        used.add(target)
        shutil.copyfile(path, asset_dir / target)
        href = f"{asset_dir.name}/{target}"
        cell = nb.cells[index]
        for output in cell.outputs:  # "recording: /tmp/.../x.html" names the copy instead
            if output.get("output_type") == "stream":
                output["text"] = (
                    output["text"].replace(str(path.resolve()), href).replace(str(path), href)
                )
        caption = {
            "written": f"The MeshCat recording this cell wrote ({html.escape(target)}).",
            "recording": "The MeshCat recording this cell published.",
            "scene": "The chapter's MeshCat scene as it stood when the chapter ended (its "
            "live server, whose address the notebook prints here, is gone).",
        }[how]
        anchor = f"replay-{Path(target).stem}"
        output = _html_output(_replay_html(href, anchor, caption), f"MeshCat replay: {href}")
        placed.append(
            {
                "cell": index,
                "file": str(asset_dir / target),
                "how": how,
                "anchor": anchor,
                "html": output,
            }
        )
    for item in placed:
        nb.cells[item["cell"]].outputs.append(item.pop("html"))
    for index, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        had_url = False
        for output in cell.outputs:
            if output.get("output_type") == "stream":
                lines = output["text"].splitlines(keepends=True)
                kept = [line for line in lines if not _LOCAL_URL.search(line)]
                had_url |= len(kept) != len(lines)
                output["text"] = "".join(kept).replace(str(scratch), "...")
            elif "text/html" in output.get("data", {}) and _LOCAL_URL.search(
                output["data"]["text/html"]
            ):
                had_url = True
                output["data"] = {"text/plain": ""}
        cell.outputs = [
            o
            for o in cell.outputs
            if not (o.get("output_type") == "stream" and not o["text"])
            and o.get("data", {}) != {"text/plain": ""}
        ]
        if had_url and not any(p["cell"] == index and p["how"] == "scene" for p in placed):
            links = (
                ", ".join(
                    f'<a href="#{p["anchor"]}">{html.escape(Path(p["file"]).name)}</a>'
                    for p in placed
                )
                or "none (this chapter recorded nothing)"
            )
            cell.outputs.append(
                _html_output(
                    '<p class="site-meshcat-note">In the notebook this cell prints the address of '
                    "MeshCat's live server, which a static page cannot reach. This page shows "
                    f"MeshCat as recordings instead, each where it was made: {links}.</p>",
                    "MeshCat: see the recordings on this page.",
                )
            )
    return placed


# TeX that mathtext does not know, and what it does know that looks the same.
_TEX_REWRITES = [
    (re.compile(r"\\xrightarrow\{((?:[^{}]|\{[^{}]*\})*)\}"), r"\\overset{\1}{\\longrightarrow}"),
    (re.compile(r"\\[Bb]ig{1,2}[lr]?(?=[()\[\]|.]|\\[{}|])"), ""),
]
_CODE_SPAN = re.compile(r"(```.*?```|~~~.*?~~~|`[^`\n]*`)", re.S)
_MATH_SPAN = re.compile(
    r"\$\$(.+?)\$\$|(?<![\\$\w])\$(?![\s$])((?:[^$\\]|\\.)+?)(?<!\s)\$(?!\d)", re.S
)
_MATH_SIZE = 40.0  # points; the images are sized in em, so only the precision depends on it


@functools.lru_cache(maxsize=None)
def tex_to_html(tex, display):
    """An <img> of the TeX ``tex`` drawn by matplotlib's mathtext (an SVG data URI, sized in
    em to sit on the text's baseline), or None where mathtext cannot draw it."""
    import matplotlib
    from matplotlib import mathtext
    from matplotlib.font_manager import FontProperties

    source = " ".join(tex.split())
    for pattern, replacement in _TEX_REWRITES:
        source = pattern.sub(replacement, source)
    prop = FontProperties(size=_MATH_SIZE)
    buffer = io.BytesIO()
    try:
        with matplotlib.rc_context(
            {"mathtext.fontset": "cm", "svg.hashsalt": "course-site", "savefig.transparent": True}
        ):
            width, height, depth, _, _ = mathtext.MathTextParser("path").parse(
                f"${source}$", dpi=72, prop=prop
            )
            mathtext.math_to_image(f"${source}$", buffer, prop=prop, dpi=72, format="svg")
    except Exception:  # a command mathtext lacks: the TeX stays as it is
        return None
    svg = re.sub(rb"<metadata>.*?</metadata>", b"", buffer.getvalue(), flags=re.S)
    scale = 1.2 if display else 1.0  # display maths a little larger, as MathJax draws it
    style = (
        f"height:{scale * height / _MATH_SIZE:.3f}em;"
        f"vertical-align:{-scale * depth / _MATH_SIZE:.3f}em"
    )
    img = (
        f'<img class="site-math" alt="{html.escape(tex.strip(), quote=True)}" style="{style}" '
        f'src="data:image/svg+xml;base64,{base64.b64encode(svg).decode()}">'
    )
    return f'<span class="site-math-display">{img}</span>' if display else img


def render_math(markdown):
    """``markdown`` with its $...$ and $$...$$ maths (outside code) drawn as images."""

    def math(match):
        drawn = tex_to_html(match.group(1) or match.group(2), match.group(1) is not None)
        return drawn if drawn is not None else match.group(0)

    parts = _CODE_SPAN.split(markdown)
    return "".join(part if k % 2 else _MATH_SPAN.sub(math, part) for k, part in enumerate(parts))


_PAGE_TEMPLATE = """{%- extends 'index.html.j2' -%}
{#- The lab template, without its CDN scripts (require.js, MathJax, mermaid, the widgets'
    manager): nothing on the page may need the network. -#}
{% block html_head_js_requirejs %}{% endblock html_head_js_requirejs %}
{% block html_head_js_mathjax %}{% endblock html_head_js_mathjax %}
{% block html_head_js_mermaidjs %}{% endblock html_head_js_mermaidjs %}
{% block jupyter_widgets %}{% endblock jupyter_widgets %}
{% block extra_css %}<style type="text/css">{{ resources.site_css }}</style>{% endblock extra_css %}
{% block body_header %}{{ super() }}{{ resources.site_nav }}{% endblock body_header %}
{% block body_footer %}{{ resources.site_nav }}{{ super() }}{% endblock body_footer %}
"""

_SITE_CSS = """
nav.site-nav { display: flex; justify-content: space-between; gap: 1em; padding: 0.6em 1em;
  margin: 0 0 1em 0; background: #f3f4f6; border-radius: 4px; font-size: 14px;
  font-family: var(--jp-ui-font-family, sans-serif); }
nav.site-nav a { text-decoration: none; }
figure.site-replay { margin: 0.5em 0; }
figure.site-replay iframe { width: 100%; height: 520px; border: 1px solid #bbb; }
figure.site-replay figcaption { font-size: 13px; color: #444; margin-top: 0.3em; }
/* Graphviz draws port graphs at their natural size; fit them to the page, as JupyterLab does. */
.jp-RenderedSVG img { max-width: 100%; height: auto; }
img.site-math { display: inline; margin: 0; max-width: none; }
span.site-math-display { display: block; text-align: center; margin: 0.8em 0; }
p.site-meshcat-note { font-style: italic; }
"""


def _nav(previous, following):
    def link(chapter, label):
        if chapter is None:
            return "<span></span>"
        return (
            f'<a href="{chapter["page_name"]}" rel="{label}">'
            f"{'&larr; ' if label == 'prev' else ''}{html.escape(chapter['title'])}"
            f"{' &rarr;' if label == 'next' else ''}</a>"
        )

    return (
        f'<nav class="site-nav">{link(previous, "prev")}'
        f'<a href="index.html" rel="index">Index</a>{link(following, "next")}</nav>'
    )


def export_page(nb, title, nav, resources_path):
    """The HTML page of the executed notebook ``nb``: the lab template, offline."""
    import jinja2
    from nbconvert import HTMLExporter

    for cell in nb.cells:  # in place: the page is the executed notebook's last use
        if cell.cell_type == "markdown":
            cell.source = render_math(cell.source)
    exporter = HTMLExporter(
        template_name="lab",
        template_file="site.html.j2",
        extra_loaders=[jinja2.DictLoader({"site.html.j2": _PAGE_TEMPLATE})],
        embed_images=True,
    )
    body, _ = exporter.from_notebook_node(
        nb,
        resources={
            "metadata": {"name": title, "path": str(resources_path)},
            "site_nav": nav,
            "site_css": _SITE_CSS,
        },
    )
    return body


_INDEX_TEMPLATE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1.0">
<title>{{ title }}</title>
<style>
body { font-family: system-ui, sans-serif; max-width: 52em; margin: 2em auto; padding: 0 1em;
  color: #222; line-height: 1.5; }
ul.chapters { list-style: none; padding: 0; }
li { margin: 0.8em 0; }
.what { color: #555; font-size: 0.9em; }
.short { background: #fff3cd; padding: 0.5em 1em; border-radius: 4px; }
</style>
</head>
<body>
<h1>{{ title }}</h1>
<p>Every chapter below was run from top to bottom when this site was built, and each page shows
what it printed and drew. The 3D scenes are MeshCat recordings that play in the page, with no
server and no network.</p>
{% if short %}<p class="short">Built in short mode (MANIPULATION_SHORT=1): the chapters' loops
were cut short. This is a test build, not the course's site.</p>{% endif %}
<ul class="chapters">
{% for chapter in chapters %}<li><a href="{{ chapter.page_name }}">{{ chapter.title }}</a>
<div class="what">{{ chapter.what }}</div></li>
{% endfor %}</ul>
<p class="what">Built {{ built }} in {{ "%.0f"|format(seconds) }} s.</p>
</body>
</html>
"""


def _what(chapter):
    figures = chapter["figures"]
    parts = []
    if figures["png"]:
        parts.append(f"{figures['png']} figure{'s' if figures['png'] != 1 else ''}")
    if figures["svg"]:
        parts.append(f"{figures['svg']} diagram{'s' if figures['svg'] != 1 else ''}")
    n = len(chapter["replays"])
    if n:
        parts.append(f"{n} MeshCat replay{'s' if n != 1 else ''}")
    return ", ".join(parts) or "text only"


def _count_figures(nb):
    counts = {"png": 0, "svg": 0}
    for cell in nb.cells:
        for output in cell.get("outputs", []):
            data = output.get("data", {})
            counts["png"] += "image/png" in data
            counts["svg"] += "image/svg+xml" in data
    return counts


# ----------------------------------------------------------------------------- the build


def build_site(out, chapters=None, short=False, cell_timeout=CELL_TIMEOUT, log=None):
    """Builds the site into ``out``: ``index.html``, one ``NN_name.html`` per chapter and its
    replays in ``NN_name/``. Returns what it wrote: the index, and per chapter its page, title,
    figures, replays and wall time in seconds.

    ``short`` runs the chapters' loops short (MANIPULATION_SHORT=1), for tests; the code path is
    the same. Raises SiteBuildError, naming the chapter and the cell, if a cell fails.
    """
    log = log or (lambda message: None)
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    start = time.monotonic()
    built = []
    for path in discover_chapters(chapters):
        name = path.stem
        log(f"{name}: running ({'short' if short else 'full'})")
        chapter_start = time.monotonic()
        nb = read_notebook(path)
        with tempfile.TemporaryDirectory(prefix=f"course-site-{name}-") as scratch:
            scratch = Path(scratch)
            replays = execute_chapter(nb, name, scratch, short, cell_timeout)
            asset_dir = out / name
            if asset_dir.exists():
                shutil.rmtree(asset_dir)
            placed = place_replays(nb, replays, scratch, asset_dir)
        if not placed:
            asset_dir.rmdir()
        built.append(
            {
                "name": name,
                "title": chapter_title(nb, name),
                "nb": nb,
                "source": str(path),
                "page": str(out / f"{name}.html"),
                "page_name": f"{name}.html",
                "figures": _count_figures(nb),
                "replays": placed,
                "seconds": time.monotonic() - chapter_start,
            }
        )
        log(f"{name}: ran in {built[-1]['seconds']:.0f} s; {_what(built[-1])}")
    for k, chapter in enumerate(built):
        nav = _nav(built[k - 1] if k > 0 else None, built[k + 1] if k + 1 < len(built) else None)
        page = export_page(chapter.pop("nb"), chapter["title"], nav, Path(chapter["source"]).parent)
        Path(chapter["page"]).write_text(page, encoding="utf-8")
        chapter["what"] = _what(chapter)
    seconds = time.monotonic() - start
    import jinja2

    index = out / "index.html"
    index.write_text(
        jinja2.Template(_INDEX_TEMPLATE).render(
            title="Full-stack robot manipulation, on Drake",
            chapters=built,
            short=short,
            built=time.strftime("%Y-%m-%d %H:%M"),
            seconds=seconds,
        ),
        encoding="utf-8",
    )
    return {
        "out": str(out),
        "index": str(index),
        "short": short,
        "seconds": seconds,
        "chapters": built,
    }


# ----------------------------------------------------------------------------- command line


def add_arguments(parser):
    parser.description = __doc__.split("\n\n")[0]
    parser.add_argument("--out", default="build/site", help="where to write it (build/site)")
    parser.add_argument(
        "--chapters",
        nargs="+",
        metavar="CHAPTER",
        help="only these chapters (02_station, or 02); default: all of them",
    )
    parser.add_argument(
        "--short",
        action="store_true",
        help="run the chapters' loops short (MANIPULATION_SHORT=1), for tests",
    )
    parser.add_argument(
        "--cell-timeout",
        type=int,
        default=CELL_TIMEOUT,
        metavar="S",
        help=f"seconds a cell may run ({CELL_TIMEOUT})",
    )


def run(args):
    def log(message):
        print(message, flush=True)

    try:
        site = build_site(
            args.out,
            chapters=args.chapters,
            short=args.short,
            cell_timeout=args.cell_timeout,
            log=log,
        )
    except SiteBuildError as error:
        print(f"course site: {error}", file=sys.stderr)
        return 1
    for chapter in site["chapters"]:
        print(f"{chapter['seconds']:7.0f} s  {chapter['page']}  ({chapter['what']})")
    print(f"{site['seconds']:7.0f} s  {site['index']}")
    return 0


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m course.site")
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
