"""``noisesel view``: the page is one offline file, bad folders are exit 2, and in a real browser (headless
Chromium) it draws the arms, moves them with the timeline and shows the paper's 6 s selection event.

The browser tests need Chromium (Debian's ``chromium``).  Without it they are skipped, unless
``NOISESEL_BROWSER_TESTS=1`` (``.ci/run`` sets it after installing Chromium), where its absence fails.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import noisesel
from noisesel.cli import app

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
runner = CliRunner()


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    """The paper scenario to 7 s (past the 6 s noise step), both variants, without figures."""
    out = tmp_path_factory.mktemp("view") / "paper"
    res = runner.invoke(app, ["run", str(CONFIGS / "paper.toml"), "--no-figures", "--set", "simulation.duration=7",
                              "--out", str(out), "--view"])
    assert res.exit_code == 0, res.output
    assert "3D view:" in res.output
    return out


def test_the_page_is_one_offline_file(paper_run):
    page = (paper_run / "view.html").read_text(encoding="utf-8")
    assert not re.findall(r"""(?:src|href)\s*=\s*["']?(?:https?:)?//""", page), "no external resource"
    assert "default-src 'none'" in page                   # the page may not fetch anything
    assert "THREE.WebGLRenderer" in page and '"variant":"with-selection"' in page
    assert len(page.encode()) < 15e6


def test_another_variant_and_out(paper_run, tmp_path):
    out = tmp_path / "w.html"
    res = runner.invoke(app, ["view", str(paper_run), "--variant", "without-selection", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert '"variant":"without-selection"' in out.read_text(encoding="utf-8")


@pytest.mark.parametrize("case, says", [("not-results", "not a noisesel results folder"),
                                        ("variant", "variant 'nope' is not in"),
                                        ("out", "must end in .html")])
def test_bad_input_is_exit_2_with_a_message(paper_run, tmp_path, case, says):
    args = {"not-results": ["view", str(tmp_path)],
            "variant": ["view", str(paper_run), "--variant", "nope"],
            "out": ["view", str(paper_run), "--out", str(tmp_path / "x.txt")]}[case]
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    assert says in res.output and "Traceback" not in res.output


def _planar_with_mesh(tmp_path: Path, mesh: str) -> Path:
    """The planar 2-link arm with a visual mesh on its first link, and a config that uses it."""
    text = (ROOT / "urdf" / "planar_2link.urdf").read_text()
    first = re.findall(r'<link name="([^"]+)"\s*>', text)[1]
    visual = f'<visual><geometry><mesh filename="{mesh}"/></geometry></visual>'
    text = re.sub(rf'(<link name="{first}"\s*>)', lambda mt: mt.group(1) + visual, text, count=1)
    assert visual in text
    tmp_path.mkdir(parents=True, exist_ok=True)
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(text)
    cfg = tmp_path / "arm.toml"
    cfg.write_text(f'extends = "{CONFIGS / "planar_ring.toml"}"\n[robot]\nurdf = "{urdf}"\n'
                   '[simulation]\nduration = 0.2\n')
    out = tmp_path / "res"
    res = runner.invoke(app, ["run", str(cfg), "--no-figures", "--out", str(out)])
    assert res.exit_code == 0, res.output
    return out


def test_a_missing_mesh_is_exit_2_and_a_broken_one_a_sphere_with_a_warning(tmp_path):
    gone = _planar_with_mesh(tmp_path / "a", str(tmp_path / "gone.stl"))
    res = runner.invoke(app, ["view", str(gone)])
    said = res.output.replace("\n", "")
    assert res.exit_code == 2 and "gone.stl" in said and "Traceback" not in said, res.output
    broken = tmp_path / "broken.stl"
    broken.parent.mkdir(exist_ok=True)
    broken.write_bytes(b"solid nothing but noise \x00\x01\x02")
    res = runner.invoke(app, ["view", str(_planar_with_mesh(tmp_path / "b", str(broken)))])
    assert res.exit_code == 0, res.output
    assert "warning:" in res.output and "broken.stl" in res.output.replace("\n", "")


# ---------------------------------------------------------------- in a real browser
def _chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        if os.environ.get("NOISESEL_BROWSER_TESTS") == "1":
            pytest.fail("NOISESEL_BROWSER_TESTS=1 but no chromium on PATH")
        pytest.skip("no chromium on PATH (apt-get install chromium)")
    return exe


def html_unescape(text: str) -> str:
    import html

    return html.unescape(text)


def _browse(page: Path, t: float, what: str, tmp_path: Path) -> tuple[str, str]:
    """Open ``page#t=<t>`` headless (a page whose name already holds a ``#``: as it is); ``what``: ``dump``
    (the DOM) or ``shot`` (a PNG in tmp_path).  Returns (stdout, stderr)."""
    args = [_chromium(), "--headless", "--no-sandbox", "--disable-gpu-sandbox", "--enable-unsafe-swiftshader",
            "--use-angle=swiftshader", "--window-size=1000,700", "--virtual-time-budget=4000",
            "--enable-logging=stderr", "--v=0", f"--user-data-dir={tmp_path / 'profile'}"]
    args += ["--dump-dom"] if what == "dump" else [f"--screenshot={tmp_path / f'shot_{t:g}.png'}"]
    name, _, fragment = str(page).partition("#")
    url = Path(name).as_uri() + "#" + (fragment or f"t={t}")
    proc = subprocess.run(args + [url], capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout, proc.stderr


def _state(page: Path, t: float, tmp_path: Path) -> dict:
    dom, err = _browse(page, t, "dump", tmp_path)
    console = [ln for ln in err.splitlines() if "CONSOLE" in ln or "Uncaught" in ln or "Refused" in ln]
    assert not console, console                            # no console message, no blocked request
    found = re.search(r'<pre id="state">([^<]*)</pre>', dom)
    assert found, dom[-2000:]
    return json.loads(found.group(1).replace("&gt;", ">").replace("&lt;", "<").replace("&amp;", "&"))


def _image(path: Path) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"), dtype=int)


@pytest.mark.slow
def test_in_chromium_the_page_loads_clean_and_the_dropped_link_changes_colour_at_6_s(paper_run, tmp_path):
    """The paper's 6 s event: agent 3's joint 1 is dropped, so the link half at sender 3 loses weight and
    changes colour between 5.5 s and 6.5 s; the state is the page's own (#state, after its first frame)."""
    page = paper_run / "view.html"
    before, after = _state(page, 5.5, tmp_path), _state(page, 6.5, tmp_path)
    assert abs(before["t"] - 5.5) < 0.05 and abs(after["t"] - 6.5) < 0.05
    link = before["links"]["3->2"], after["links"]["3->2"]
    assert link[0]["heard"] and link[1]["heard"]
    assert link[1]["weight"] < link[0]["weight"] - 0.2
    assert link[0]["color"] != link[1]["color"]


@pytest.mark.slow
def test_in_chromium_the_arms_are_drawn_and_move_with_the_timeline(paper_run, tmp_path):
    page = paper_run / "view.html"
    _browse(page, 0.3, "shot", tmp_path)
    _browse(page, 3.0, "shot", tmp_path)
    a, b = _image(tmp_path / "shot_0.3.png"), _image(tmp_path / "shot_3.png")
    scene = slice(220, 600)                                # below the legend, above the timeline
    background = np.array([244, 244, 248])
    drawn = (np.abs(a[scene] - background).sum(axis=2) > 60).mean()
    assert drawn > 0.01, f"the canvas is almost blank ({drawn:.4f} of the pixels differ from the background)"
    moved = (np.abs(a[scene] - b[scene]).sum(axis=2) > 60).mean()
    assert moved > 0.002, f"the scene did not change between 0.3 s and 3 s ({moved:.4f})"


# ---------------------------------------------------------------- noisesel report
SWEEP = ROOT / "docs" / "data" / "studies" / "faults"


def test_a_run_report_has_the_headline_and_the_3d_view(paper_run, tmp_path):
    out = tmp_path / "run.html"
    res = runner.invoke(app, ["report", str(paper_run), "--out", str(out)])
    assert res.exit_code == 0 and "run report:" in res.output, res.output
    page = out.read_text(encoding="utf-8")
    assert 'id="headline"' in page and "<iframe" in page and "srcdoc=" in page
    assert "selection harmed no agent" in page or "selection raised" in page
    assert not re.findall(r"""(?:src|href)\s*=\s*["']?(?:https?:)?//""", page)


def test_a_sweep_report_has_its_tables_forest_plot_and_plots(tmp_path):
    out = tmp_path / "sweep.html"
    res = runner.invoke(app, ["report", str(SWEEP), "--out", str(out)])
    assert res.exit_code == 0 and "sweep report:" in res.output, res.output
    page = out.read_text(encoding="utf-8")
    assert 'id="comparisons"' in page and 'id="cells"' in page and "image/svg+xml" in page
    assert page.count("data:image/png;base64,") >= 10


def test_report_refuses_a_folder_that_is_neither(tmp_path):
    res = runner.invoke(app, ["report", str(tmp_path)])
    assert res.exit_code == 2 and "neither a results folder" in res.output.replace("\n", " ")
    assert "Traceback" not in res.output


@pytest.mark.slow
def test_in_chromium_the_report_tables_sort_and_its_figures_decode(tmp_path):
    out = tmp_path / "sweep.html"
    assert runner.invoke(app, ["report", str(SWEEP), "--out", str(out)]).exit_code == 0
    states = {}
    for order in ("asc", "desc"):
        dom, err = _browse(Path(f"{out}#sort=comparisons:ratio_b_over_a:{order}"), 0, "dump", tmp_path)
        assert not [ln for ln in err.splitlines() if "CONSOLE" in ln or "Refused" in ln]
        found = re.search(r'<pre id="state">([^<]*)</pre>', dom)
        assert found, dom[-1000:]
        states[order] = json.loads(html_unescape(found.group(1)))
    for order, state in states.items():
        table = state["tables"]["comparisons"]
        assert table["sorted"].endswith(order) and table["rows"] > 10
        assert state["figures"] >= 10 and state["broken"] == 0
    header = ["grid:selection.kind", "a", "b", "metric", "n", "mean_a", "mean_b", "ratio_b_over_a"]
    col = header.index("ratio_b_over_a")
    low, high = (float(states[o]["tables"]["comparisons"]["first"][col]) for o in ("asc", "desc"))
    assert low < 1.0 < high


@pytest.mark.slow
@pytest.mark.parametrize("arm, layout", [("panda", "line"), ("z1", "grid"), ("ur5", "ring")])
def test_example_robot_data_arms_are_drawn_with_their_meshes(arm, layout, tmp_path):
    """The Panda (fingers locked), the Z1 (gripper locked) and the UR5: every visual part is a mesh, each mesh
    file is stored once for the five arms, and the layout of output.layout places them."""
    from noisesel.study.report import write_results
    from noisesel.study.view import scene_data

    from .test_arms import ARMS, ring_config

    robot, pose = ARMS[arm]
    cfg = noisesel.with_overrides(ring_config(robot, pose, duration=0.05), {"output.layout": layout})
    out = tmp_path / arm
    write_results(noisesel.simulate(cfg), out, config_text=cfg.to_toml())
    data = scene_data(out)
    assert data["parts"] and all(p["kind"] == "mesh" for p in data["parts"])
    assert len(data["meshes"]) <= len(data["parts"])
    bases = np.array(data["bases"])
    if layout == "line":
        assert np.ptp(bases[:, 1]) == 0 and np.ptp(bases[:, 0]) > 0
    elif layout == "ring":
        radii = np.hypot(bases[:, 0], bases[:, 1])
        assert np.ptp(radii) < 1e-9
    else:
        assert len({round(y, 9) for y in bases[:, 1]}) == 2        # 5 arms: rows of 3 and 2
