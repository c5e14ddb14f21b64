"""The reproduction report: the findings checklist on hand-made metrics, and one short reproduce run."""

from __future__ import annotations

import copy
import json
import re
import sys
from dataclasses import replace

import numpy as np
import pytest
from PIL import Image

from formation_mpc.cli import main
from formation_mpc.errors import InputError
from formation_mpc.experiments.reproduce import PAPER_GRID, reproduce
from formation_mpc.outputs.report import paper_findings, paper_metrics, tables_markdown

ORDER = [("a", "straight"), ("a", "turn"), ("a", "curved"), ("b", "straight"), ("b", "turn"),
         ("b", "curved"), ("c", "straight"), ("c", "curved"), ("d", "turn")]


def metrics(strategy: str, path: str, ttg: float | None, mean: float, peak: float) -> dict:
    return {
        "strategy": strategy, "path": path, "time_to_goal_s": ttg, "outcome": "goal" if ttg else "timeout",
        "formation_deviation_mean_m": mean, "formation_deviation_max_m": peak,
    }


def all_agree() -> list[dict]:
    """Hand-made numbers in which every claim holds."""
    return [
        metrics("single", "straight", 10.0, 0.05, 0.20), metrics("dual", "straight", 20.0, 0.03, 0.10),
        metrics("single", "turn", 12.0, 0.07, 0.40), metrics("dual", "turn", 18.0, 0.06, 0.50),
        metrics("single", "curved", 11.0, 0.10, 0.45), metrics("dual", "curved", 19.0, 0.05, 0.15),
    ]


def verdicts(findings) -> dict[tuple[str, str], bool]:
    return {(f.key, f.path): f.reproduced for f in findings}


def test_the_papers_own_numbers_reproduce_every_finding():
    findings = paper_findings(paper_metrics())
    assert [(f.key, f.path) for f in findings] == ORDER
    assert all(f.reproduced for f in findings)
    # Table II and III as printed in the paper
    turn = next(f for f in findings if (f.key, f.path) == ("d", "turn"))
    assert "0.4019" in turn.evidence and "0.4674" in turn.evidence


def test_each_finding_follows_its_own_numbers():
    assert all(verdicts(paper_findings(all_agree())).values())
    flipped = all_agree()
    flipped[2]["time_to_goal_s"] = 25.0  # single slower on the turn
    flipped[5]["formation_deviation_mean_m"] = 0.2  # dual worse mean on curved
    flipped[1]["formation_deviation_max_m"] = 0.3  # dual worse max on straight
    flipped[3]["formation_deviation_max_m"] = 0.3  # dual lower max on the turn
    got = verdicts(paper_findings(flipped))
    wrong = {("a", "turn"), ("b", "curved"), ("c", "straight"), ("d", "turn")}
    assert {k for k, v in got.items() if not v} == wrong


def test_ties_do_not_reproduce_a_finding():
    tied = all_agree()
    tied[1]["time_to_goal_s"] = 10.0  # same time as single on straight
    tied[5]["formation_deviation_max_m"] = 0.45 - 5e-5  # dual vs single on curved: within 1e-4 m
    tied[0]["formation_deviation_mean_m"] = 1e-16  # rounding noise on both
    tied[1]["formation_deviation_mean_m"] = 2e-16
    findings = paper_findings(tied)
    got = verdicts(findings)
    assert not got[("a", "straight")] and not got[("c", "curved")] and not got[("b", "straight")]
    assert sum(got.values()) == 6
    assert "equal within" in next(f for f in findings if (f.key, f.path) == ("c", "curved")).evidence
    # a finer resolution separates them again
    assert verdicts(paper_findings(tied, deviation_resolution_m=1e-6))[("c", "curved")]


def test_runs_that_miss_the_goal_or_are_missing():
    data = all_agree()
    data[1]["time_to_goal_s"] = None  # dual never reached the goal on straight: single is sooner
    data[2]["time_to_goal_s"] = None  # single never reached it on the turn: not sooner
    got = verdicts(paper_findings(data))
    assert got[("a", "straight")] and not got[("a", "turn")]
    both = all_agree()
    both[4]["time_to_goal_s"] = both[5]["time_to_goal_s"] = None
    assert not verdicts(paper_findings(both))[("a", "curved")]
    without_dual_turn = [m for m in all_agree() if (m["strategy"], m["path"]) != ("dual", "turn")]
    findings = paper_findings(without_dual_turn)
    missing = [f for f in findings if f.path == "turn"]
    assert len(missing) == 3 and not any(f.reproduced for f in missing)
    assert all("no dual run" in f.evidence for f in missing)


def test_a_collision_that_went_on_is_judged_on_its_goal_time_and_shown_as_a_collision():
    data = all_agree()
    data[0].update(time_to_goal_s=None, goal_reached_s=10.0, outcome="collision", min_clearance_m=-0.02)
    findings = paper_findings(data)
    first = findings[0]
    assert first.reproduced and "single 10.00 s (collision)" in first.evidence
    data[0]["goal_reached_s"] = 25.0  # later than dual's 20 s: the finding fails on the number
    assert not paper_findings(data)[0].reproduced
    data[0]["goal_reached_s"] = None  # braked at the contact, never at the goal
    assert not paper_findings(data)[0].reproduced
    data[0]["goal_reached_s"] = 10.0
    lines = tables_markdown(data).splitlines()
    row = next(line for line in lines if line.startswith("| Single leader | straight"))
    cells = [c.strip() for c in row.strip("|").split("|")][2:]
    assert cells == ["10.00", "12.1", "-2.10", "collision", "-0.0200"]


def test_paper_findings_does_not_change_its_input():
    data = all_agree()
    before = copy.deepcopy(data)
    paper_findings(data)
    assert data == before


def test_tables_quote_ours_the_papers_and_the_difference():
    text = tables_markdown(all_agree())
    row = next(line for line in text.splitlines() if line.startswith("| Dual leader | curved | 19.00"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[2:5] == ["19.00", "22.8", "-3.80"]
    dev = [line for line in text.splitlines() if line.startswith("| Single leader | turn |")][1]
    cells = [c.strip() for c in dev.strip("|").split("|")]
    assert cells[2:] == ["0.0700", "0.0706", "-0.0006", "0.4000", "0.4019", "-0.0019"]


# -- the whole reproduction, kept short --------------------------------------------------------------------

@pytest.fixture(scope="module")
def reproduction(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce") / "out"
    lines: list[str] = []
    markdown, results, findings = reproduce(out, replace(PAPER_GRID, duration_s=1.0), echo=lines.append)
    return out, markdown, results, findings, lines


def test_reproduce_writes_report_with_both_tables_and_the_checklist(reproduction):
    out, markdown, results, findings, lines = reproduction
    assert (out / "report.md").read_text() == markdown
    assert len(results) == 6
    on_disk = [json.loads((out / f"{s}_{p}" / "metrics.json").read_text())
               for s in ("single", "dual") for p in ("straight", "turn", "curved")]
    for m in on_disk:
        name = "Single leader" if m["strategy"] == "single" else "Dual leader"
        rows = [line for line in markdown.splitlines() if line.startswith(f"| {name} | {m['path']} |")]
        table3 = rows[1]
        assert f"| {m['formation_deviation_mean_m']:.4f} |" in table3
        assert f"| {m['formation_deviation_max_m']:.4f} |" in table3
    for value in ("12.1", "21.7", "19.4", "0.0469", "0.4794", "0.1372"):
        assert f"| {value} |" in markdown
    checklist = [line for line in markdown.splitlines() if re.match(r"- \[[x ]\] \([abcd]\)", line)]
    expected = paper_findings(on_disk)
    assert len(checklist) == len(expected) == 9
    for line, f in zip(checklist, expected, strict=True):
        assert line.startswith(f"- [{'x' if f.reproduced else ' '}] ({f.key}) {f.path}:")
    assert [(f.key, f.path, f.reproduced) for f in findings] == [
        (f.key, f.path, f.reproduced) for f in expected
    ]
    # progress: one line per run, per animation, and the end
    assert sum(bool(re.match(r"\[\d/6\] (single|dual) ", line)) for line in lines) == 6
    assert sum("animation" in line for line in lines) == 6


def test_reproduce_writes_wide_figures_and_one_animation_per_run(reproduction):
    out, markdown, results, _, _ = reproduction
    for strategy in ("single", "dual"):
        assert f"](fig_{strategy}.png)" in markdown
        with Image.open(out / f"fig_{strategy}.png") as image:
            assert image.size[0] >= 1200 and image.size[1] >= 1000
    for r in results:
        folder = out / f"{r.metrics['strategy']}_{r.metrics['path']}"
        with Image.open(folder / "figure.png") as image:
            assert image.size[0] >= 1200
        sim_time = r.metrics["sim_time_s"]
        with Image.open(folder / "animation.gif") as gif:
            assert gif.n_frames == int(np.floor(sim_time / 0.1 + 1e-9)) + 1
        assert f"({folder.name}/animation.gif)" in markdown
    assert (out / "summary.csv").read_text().count("\n") == 7


def test_reproduce_checks_for_matplotlib_before_simulating(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(InputError, match=r"formation-mpc\[plot\]"):
        reproduce(tmp_path / "out", replace(PAPER_GRID, duration_s=0.1))
    assert not (tmp_path / "out").exists()


def test_cli_reproduce_bad_input_writes_nothing(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(sys, "argv", ["formation-mpc", "reproduce", "--out", str(tmp_path / "r"),
                                      "--set", "mpc.horizon=0"])
    with pytest.raises(SystemExit) as exc:
        main()
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.startswith("error: ") and "mpc.horizon" in err
    assert "Traceback" not in err
    assert not (tmp_path / "r").exists()


def test_columns_markdown_puts_the_paper_beside_each_set_of_runs() -> None:
    from formation_mpc.outputs.report import columns_markdown, paper_metrics

    worse = [dict(m, time_to_goal_s=(m["time_to_goal_s"] + (20 if m["strategy"] == "single" else 0)))
             for m in paper_metrics()]
    text = columns_markdown([("a", paper_metrics()), ("b", worse)])
    assert "| finding | claim | paper | a | b |" in text
    assert "| **held** | | 9 of 9 | 9 of 9 | 6 of 9 |" in text
    assert "| Single leader | straight | time to goal (s) | 12.10 | 12.10 | 32.10 |" in text
