"""The course's static site (`python -m course site`), built for one chapter and looked at in
Debian's headless chromium.

Chapter 2 is the cheapest chapter with both a matplotlib figure and a MeshCat recording (its
soup-can grasp, written by record_to_html). It is built in full mode, the site's own code path:
its loops run as long in full mode as short, because the build presses the teleoperation loop's
Stop button. The page must link to the index and back, load nothing from the network, show its
figure (the <img> on the page, drawn by chromium, is the figure's pixels) and show the replay
(the copied recording, opened from the page's <iframe>, draws the robot where an empty MeshCat
draws nothing).
"""

import base64
import io
import re
from pathlib import Path

import nbformat
import numpy as np
import pytest
from bs4 import BeautifulSoup
from PIL import Image

from course.site import SiteBuildError, build_site

from chromium import CHROMIUM, changed_fraction, middle, orange, screenshot

CHAPTER = "02_station"
# A chapter's cell may not run longer than this here (a Stop button never pressed would
# otherwise hold the test for the site's own generous timeout).
CELL_TIMEOUT = 300


def external_resources(soup):
    """Everything the page would load from the network (links to follow do not count)."""
    urls = [tag.get("src") for tag in soup.find_all(["script", "img", "iframe"])]
    urls += [tag.get("href") for tag in soup.find_all("link")]
    return [u for u in urls if u and re.match(r"(https?:)?//", u)]


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    out = tmp_path_factory.mktemp("site")
    return build_site(out, chapters=[CHAPTER], cell_timeout=CELL_TIMEOUT)


def test_index_and_chapter_page_link_to_each_other_offline(site):
    out = Path(site["out"])
    assert not site["short"] and [c["name"] for c in site["chapters"]] == [CHAPTER]
    index = BeautifulSoup((out / "index.html").read_text(encoding="utf-8"), "html.parser")
    page = BeautifulSoup((out / f"{CHAPTER}.html").read_text(encoding="utf-8"), "html.parser")
    link = index.find("a", href=f"{CHAPTER}.html")
    assert link is not None and link.get_text() == "Chapter 2: The manipulation station"
    assert page.find("a", href="index.html") is not None
    assert external_resources(index) == [] and external_resources(page) == []
    # The dead live-server address is gone; the maths is drawn, not left to a CDN's MathJax.
    assert "localhost" not in str(page)
    assert page.find("img", class_="site-math") is not None


@pytest.mark.skipif(
    not CHROMIUM.exists(), reason="needs Debian's chromium browser: apt-get install chromium"
)
def test_chapter_page_shows_its_figure_and_its_meshcat_replay(site, tmp_path):
    from pydrake.geometry import Meshcat, MeshcatParams

    page_path = Path(site["chapters"][0]["page"])
    page = BeautifulSoup(page_path.read_text(encoding="utf-8"), "html.parser")

    # The figure: the page's first matplotlib PNG, as its <img> tag stands, in a page of its own.
    figures = [
        img
        for img in page.select(".jp-OutputArea-output img")
        if img.get("src", "").startswith("data:image/png;base64,")
    ]
    assert figures, "no figure on the page"
    png = Image.open(io.BytesIO(base64.b64decode(figures[0]["src"].split(",", 1)[1])))
    expected = np.asarray(
        Image.alpha_composite(Image.new("RGBA", png.size, "white"), png.convert("RGBA")).convert(
            "RGB"
        ),
        dtype=int,
    )
    figures[0]["style"] = "display:block;max-width:none"  # at its own size, as the PNG's pixels
    figure_page = tmp_path / "figure.html"
    figure_page.write_text(
        f'<!DOCTYPE html><html><body style="margin:0;background:white">{figures[0]}</body></html>',
        encoding="utf-8",
    )
    shown = screenshot(figure_page.as_uri(), tmp_path / "figure.png", offline=True)
    h, w = min(shown.shape[0], expected.shape[0]), min(shown.shape[1], expected.shape[1])
    assert np.mean(expected[:h, :w] < 200) > 0.05, "the figure is blank"
    assert np.mean(np.abs(shown[:h, :w] - expected[:h, :w])) < 8, "chromium drew another picture"

    # The replay: the recording the page's <iframe> names, next to the page, against an empty
    # MeshCat's standalone page.
    frames = page.select("figure.site-replay iframe")
    assert frames, "no MeshCat replay on the page"
    replay = page_path.parent / frames[0]["src"]
    assert replay.is_file() and replay.parent.name == CHAPTER, f"no replay at {replay}"
    assert not re.search(
        r'<(?:script|link|img|iframe)\b[^>]*(?:src|href)="(?:https?:)?//',
        replay.read_text(encoding="utf-8"),
    ), "the replay loads from the network"
    empty_html = tmp_path / "empty.html"
    empty_html.write_text(Meshcat(MeshcatParams(port=0)).StaticHtml(), encoding="utf-8")
    scene = screenshot(replay.as_uri(), tmp_path / "replay.png", offline=True)
    empty = screenshot(empty_html.as_uri(), tmp_path / "empty.png", offline=True)
    changed = changed_fraction(middle(scene), middle(empty))
    assert changed > 0.1, f"only {changed:.1%} of the replay's middle pixels changed"
    assert orange(scene) > 0.002, f"the robot's orange is {orange(scene):.2%} of the replay"


def test_a_failing_cell_fails_the_build_naming_chapter_and_cell(tmp_path):
    notebook = tmp_path / "99_broken.ipynb"
    nbformat.write(
        nbformat.v4.new_notebook(
            cells=[
                nbformat.v4.new_markdown_cell("# Broken"),
                nbformat.v4.new_code_cell("x = 1"),
                nbformat.v4.new_code_cell("print(x)\nraise ValueError('this cell is broken')"),
            ]
        ),
        notebook,
    )
    with pytest.raises(SiteBuildError) as error:
        build_site(tmp_path / "site", chapters=[notebook])
    message = str(error.value)
    assert "chapter 99_broken: cell 2 (code cell 2" in message, message
    assert "ValueError: this cell is broken" in message, message
    assert not (tmp_path / "site" / "index.html").exists()
