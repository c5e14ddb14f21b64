"""formation-mpc tune: seeded studies repeat, an interrupted study resumes, best.toml runs."""

from __future__ import annotations

import os

import pytest

optuna = pytest.importorskip("optuna")

from formation_mpc.errors import InputError  # noqa: E402
from formation_mpc.experiments.tune import (  # noqa: E402
    SPACE,
    apply_params,
    baseline_params,
    fail_stale_trials,
    open_study,
    plan_evaluation,
    run_study,
)
from formation_mpc.settings.schema import paper_config  # noqa: E402

NOISE = ["noise.measurement_position_std=0.02", "noise.actuation_std=0.04", "goal.max_time_s=12"]


@pytest.fixture(scope="module")
def ev():
    return plan_evaluation("dual", None, NOISE, ["straight"], ["square"], runs=1, seed=5)


def complete(study):
    return study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))


def test_the_baseline_is_the_papers_table_one():
    for strategy in ("single", "dual"):
        assert apply_params(paper_config(strategy), baseline_params(strategy)) == paper_config(strategy)
    assert {p.key for p in SPACE} == set(baseline_params("dual"))


def test_same_seed_one_job_same_trials(ev, tmp_path):
    a = run_study(tmp_path / "a.journal", "s", 3, ev, trials=3)
    b = run_study(tmp_path / "b.journal", "s", 3, ev, trials=3)
    c = run_study(tmp_path / "c.journal", "s", 4, ev, trials=3)
    assert [t.params for t in complete(a)] == [t.params for t in complete(b)]
    assert [t.values for t in complete(a)] == [t.values for t in complete(b)]
    assert complete(a)[0].user_attrs["baseline"] and complete(a)[0].params == baseline_params("dual")
    assert [t.params for t in complete(a)][1:] != [t.params for t in complete(c)][1:]


def test_an_interrupted_study_resumes(ev, tmp_path):
    storage = tmp_path / "study.journal"

    def interrupt_after_two(study, target):
        if len(complete(study)) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(storage, "s", 1, ev, trials=4, progress=interrupt_after_two)
    before = [t.params for t in complete(open_study(storage, "s", 1))]
    assert len(before) == 2
    study = run_study(storage, "s", 1, ev, trials=4)
    after = complete(study)
    assert len(after) == 4
    assert [t.params for t in after[:2]] == before  # kept, not redone
    assert sum(bool(t.user_attrs.get("baseline")) for t in after) == 1


def test_a_study_of_other_settings_is_refused(ev, tmp_path):
    storage = tmp_path / "study.journal"
    run_study(storage, "s", 1, ev, trials=1)
    other = plan_evaluation("dual", None, NOISE, ["straight"], ["square"], runs=2, seed=5)
    with pytest.raises(InputError, match="--storage"):
        run_study(storage, "s", 1, other, trials=2)


def test_a_trial_whose_process_died_is_failed(ev, tmp_path):
    import socket

    study = open_study(tmp_path / "study.journal", "s", 1, ev)
    trial = study.ask()
    trial.set_user_attr("host", socket.gethostname())
    trial.set_user_attr("pid", 2**22 + 12345)  # above the default pid_max: no such process
    alive = study.ask()
    alive.set_user_attr("host", socket.gethostname())
    alive.set_user_attr("pid", os.getpid())
    assert fail_stale_trials(study) == 1
    states = {t.number: t.state for t in study.get_trials()}
    assert states[trial.number] == optuna.trial.TrialState.FAIL
    assert states[alive.number] == optuna.trial.TrialState.RUNNING


def test_tune_writes_a_toml_that_run_accepts(cli, tmp_path):
    out = tmp_path / "tune"
    code, _, err = cli(
        "tune", "--strategy", "dual", "--paths", "straight", "--formations", "square", "--runs", "1",
        "--trials", "2", "--set", "goal.max_time_s=12", "--out", str(out),
    )
    assert code == 0, err
    for name in ("trials.csv", "pareto.csv", "best.toml", "pareto.png", "study.journal"):
        assert (out / name).exists(), name
    assert "tune: 2/2" in err
    code, _, err = cli("run", "--config", str(out / "best.toml"), "--path", "straight", "--duration", "2")
    assert code == 0, err


def test_tune_bad_input_is_one_line(cli, tmp_path):
    code, _, err = cli("tune", "--trials", "0", "--out", str(tmp_path / "x"))
    assert code == 2 and err.startswith("error: --trials")
    code, _, err = cli("tune", "--paths", "nowhere", "--out", str(tmp_path / "x"))
    assert code == 2 and err.startswith("error: ") and "Traceback" not in err


def test_a_narrowed_study_searches_only_its_params_and_keeps_the_full_baseline(tmp_path):
    ev = plan_evaluation(
        "dual", None, NOISE, ["straight"], ["square"], runs=1, seed=5, searched=["mpc.horizon"]
    )
    study = run_study(tmp_path / "n.journal", "s", 2, ev, trials=2)
    baseline, other = complete(study)
    assert baseline.user_attrs["baseline"] and set(other.params) == {"mpc.horizon"}
    with pytest.raises(InputError, match="--params"):
        plan_evaluation("dual", None, NOISE, ["straight"], ["square"], runs=1, seed=5, searched=["mpc.nope"])
