"""report.html as a reader's browser shows it: headless Chromium loads the report
of a quick reproduction; every image decodes, every internal link leads to an
element of the page, the console shows no error and the text names every claim.

The page is loaded with two small scripts added around the report (one at the
start of <head> that records errors and console messages, one at the end of
<body> that checks the images and links after the load event and writes the
findings into the page); Chromium's --dump-dom returns the page with them.
Its own log on stderr is scanned for console messages as well. The same checks
on a deliberately broken copy show that they find what they look for.

Outside CI the test is skipped when no Chromium is installed; in CI (CI set)
a missing browser fails it (.ci/run installs chromium).
"""

from __future__ import annotations

import html as _html
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from cosim.reproduction import claims

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "chrome")

_HEAD = """<script>window.__errors=[];
window.addEventListener('error',function(e){var t=e.target;
window.__errors.push(String(e.message||(t&&(t.src||t.href)&&('failed to load '+(t.alt||t.src||t.href).slice(0,80)))||'error'));},true);
['error','warn'].forEach(function(k){var o=console[k];console[k]=function(){
window.__errors.push(k+': '+Array.prototype.join.call(arguments,' '));o.apply(console,arguments);};});
</script>"""
_TAIL = """<script>window.addEventListener('load',function(){
var imgs=[].slice.call(document.images);
var bad=imgs.filter(function(i){return !(i.complete&&i.naturalWidth>0);}).map(function(i){return i.alt;});
var links=[].slice.call(document.querySelectorAll('a[href^="#"]'));
var dead=links.filter(function(a){return !document.getElementById(decodeURIComponent(a.getAttribute('href').slice(1)));}).map(function(a){return a.getAttribute('href');});
var r={images:imgs.length,broken_images:bad,links:links.length,dead_links:dead,errors:window.__errors,
text:document.body.innerText.length};
var p=document.createElement('pre');p.id='browser-check';p.textContent=JSON.stringify(r);
document.body.appendChild(p);});</script>"""


def _browser() -> str | None:
    for name in BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.fixture(scope="module")
def browser() -> str:
    path = _browser()
    if path is None:
        if os.environ.get("CI"):
            pytest.fail("no Chromium in CI: .ci/run installs it (apt-get install chromium)")
        pytest.skip("no Chromium installed (apt-get install chromium)")
    return path


def _check(browser: str, page: Path, tmp: Path) -> tuple[dict, str, list[str]]:
    """Load ``page`` with the check scripts; (findings, the page's text, console lines)."""
    text = page.read_text(encoding="utf-8")
    assert "<head>" in text and "</body>" in text
    probe = tmp / ("probe_" + page.name)
    probe.write_text(text.replace("<head>", "<head>" + _HEAD, 1).replace(
        "</body>", _TAIL + "</body>", 1), encoding="utf-8")
    profile = tmp / "profile"
    proc = subprocess.run(
        [browser, "--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run",
         "--disable-extensions", f"--user-data-dir={profile}", "--enable-logging=stderr",
         "--v=0", "--virtual-time-budget=15000", "--dump-dom", probe.resolve().as_uri()],
        capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    m = re.search(r'<pre id="browser-check">(.*?)</pre>', proc.stdout, re.S)
    assert m, "the check script did not run: " + proc.stdout[-500:]
    found = json.loads(_html.unescape(m.group(1)))
    body = re.sub(r"<script.*?</script>", " ", proc.stdout, flags=re.S)
    page_text = _html.unescape(re.sub(r"<[^>]+>", " ", body))
    console = [line for line in proc.stderr.splitlines() if ":CONSOLE" in line]
    return found, page_text, console


def test_report_html_in_a_browser(repro, browser, tmp_path):
    found, text, console = _check(browser, repro / "report.html", tmp_path)
    embedded = (repro / "report.html").read_text().count("<img ")
    assert found["images"] == embedded > 0
    assert found["broken_images"] == []
    assert found["links"] > 0 and found["dead_links"] == []
    assert found["errors"] == [] and console == [], (found["errors"], console)
    for c in claims.CLAIMS:
        assert c.id in text, c.id


def test_the_browser_check_finds_broken_pages(repro, browser, tmp_path):
    """A copy with a broken image, a dead link and a console error: each is found."""
    page = (repro / "report.html").read_text()
    broken = page.replace("data:image/png;base64,", "data:image/png;base64,AAAA", 1)
    broken = broken.replace("</body>", "<a href='#no-such-section'>x</a>"
                            "<script>console.error('deliberate')</script></body>", 1)
    path = tmp_path / "broken.html"
    path.write_text(broken)
    found, _, _ = _check(browser, path, tmp_path)
    assert len(found["broken_images"]) == 1
    assert found["dead_links"] == ["#no-such-section"]
    assert any("deliberate" in e for e in found["errors"])
