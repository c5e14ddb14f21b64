"""MCAP export: read the file back with the mcap reader and compare every message with the log."""

from __future__ import annotations

import json
import sys
from collections import Counter, defaultdict

import numpy as np
import pytest

pytest.importorskip("mcap")
from mcap.reader import make_reader  # noqa: E402

from formation_mpc import simulate  # noqa: E402
from formation_mpc.errors import InputError  # noqa: E402
from formation_mpc.outputs.export_mcap import SCHEMAS, require_mcap, write_mcap  # noqa: E402


@pytest.fixture(scope="module")
def run():
    return simulate(strategy="single", path="curved", duration_s=1.0)


@pytest.fixture(scope="module")
def messages(run, tmp_path_factory):
    path = tmp_path_factory.mktemp("mcap") / "run.mcap"
    counts = write_mcap(run.scenario, run.log, path, metrics=run.metrics)
    by_topic: dict[str, list] = defaultdict(list)
    schema_names = {}
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            by_topic[channel.topic].append((message.log_time, json.loads(message.data)))
            schema_names[channel.topic] = (schema.name, schema.encoding, channel.message_encoding)
    with open(path, "rb") as stream:
        metadata = {m.name: dict(m.metadata) for m in make_reader(stream).iter_metadata()}
    by_topic["metadata"] = metadata  # type: ignore[assignment]
    return counts, by_topic, schema_names, summary


def yaw_of(q: dict) -> float:
    """Rotation about z (rad) of a unit quaternion."""
    sin_part = 2.0 * (q["w"] * q["z"] + q["x"] * q["y"])
    cos_part = 1.0 - 2.0 * (q["y"] ** 2 + q["z"] ** 2)
    return float(np.arctan2(sin_part, cos_part))


def test_one_pose_message_per_robot_per_step(run, messages):
    counts, by_topic, schema_names, summary = messages
    steps, n = run.log.steps, run.log.states.shape[1]
    assert steps == 20 and n == 4
    for i in range(n):
        for kind in ("pose", "state"):  # every state, the final one included
            assert len(by_topic[f"/robot_{i}/{kind}"]) == steps + 1
        for kind in ("reference", "prediction"):  # one per plan: none from the final state
            assert len(by_topic[f"/robot_{i}/{kind}"]) == steps
        final = by_topic[f"/robot_{i}/state"][-1][1]
        assert final["t"] == pytest.approx(run.log.t[-1])
        assert [final[c] for c in ("x", "y", "theta", "v")] == pytest.approx(list(run.log.states[-1, i]))
        assert all(final[c] is None for c in ("a", "omega", "ref_x", "ref_y", "ref_v"))
    for topic in ("/payload", "/robots", "/metrics"):
        assert len(by_topic[topic]) == steps + 1
    assert len(by_topic["/paths"]) == 1
    assert summary.statistics.message_count == n * (4 * steps + 2) + 3 * (steps + 1) + 1
    topics = {t: len(m) for t, m in by_topic.items() if t.startswith("/")}
    assert dict(Counter(topics)) == counts


def test_poses_are_the_logged_states(run, messages):
    _, by_topic, schema_names, _ = messages
    log = run.log
    for i in range(log.states.shape[1]):
        assert schema_names[f"/robot_{i}/pose"] == ("foxglove.PoseInFrame", "jsonschema", "json")
        for k, (log_time, msg) in enumerate(by_topic[f"/robot_{i}/pose"]):
            assert log_time == round(log.t[k] * 1e9)
            assert msg["timestamp"]["sec"] * 10**9 + msg["timestamp"]["nsec"] == log_time
            assert msg["frame_id"] == "world"
            pos, q = msg["pose"]["position"], msg["pose"]["orientation"]
            expected = [*log.states[k, i, :2], 0.0]
            np.testing.assert_allclose([pos["x"], pos["y"], pos["z"]], expected, atol=1e-12)
            assert np.hypot(np.hypot(q["x"], q["y"]), np.hypot(q["z"], q["w"])) == pytest.approx(1.0)
            wrapped = np.angle(np.exp(1j * (yaw_of(q) - log.states[k, i, 2])))
            assert abs(wrapped) < 1e-9


def test_references_predictions_and_states(run, messages):
    _, by_topic, schema_names, _ = messages
    log = run.log
    k, i = 7, 2
    ref = by_topic[f"/robot_{i}/reference"][k][1]["pose"]["position"]
    np.testing.assert_allclose([ref["x"], ref["y"]], log.references[k, i, :2], atol=1e-12)
    assert schema_names[f"/robot_{i}/prediction"][0] == "foxglove.PosesInFrame"
    poses = by_topic[f"/robot_{i}/prediction"][k][1]["poses"]
    assert len(poses) == log.predictions.shape[2]
    xy = np.array([[p["position"]["x"], p["position"]["y"]] for p in poses])
    np.testing.assert_allclose(xy, log.predictions[k, i, :, :2], atol=1e-12)
    state = by_topic[f"/robot_{i}/state"][k][1]
    np.testing.assert_allclose([state["v"], state["a"], state["omega"]],
                               [log.states[k, i, 3], *log.inputs[k, i]], atol=1e-12)


def test_payload_polygon_passes_through_the_robots(run, messages):
    _, by_topic, schema_names, _ = messages
    assert schema_names["/payload"][0] == "foxglove.SceneUpdate"
    k = 12
    entity = by_topic["/payload"][k][1]["entities"][0]
    line = entity["lines"][0]
    assert line["type"] == 1  # LINE_LOOP: a closed polygon
    corners = {(round(p["x"], 9), round(p["y"], 9)) for p in line["points"]}
    assert corners == {(round(x, 9), round(y, 9)) for x, y in run.log.states[k, :, :2]}
    p = run.log.states[k, :, :2]
    spacing = run.scenario.settings.formation.spacing
    worst = max(abs(np.hypot(*(p[a] - p[b])) - spacing) for a, b in run.scenario.formation.side_pairs)
    meta = {m["key"]: m["value"] for m in entity["metadata"]}
    assert float(meta["formation_deviation_m"]) == pytest.approx(worst, abs=1e-6)
    paths = by_topic["/paths"][0][1]["entities"][0]["lines"]
    assert len(paths) == 1 + len(run.scenario.tracks)
    assert len(paths[0]["points"]) == len(run.scenario.centerline)


def test_messages_satisfy_their_json_schemas(messages):
    jsonschema = pytest.importorskip("jsonschema")
    _, by_topic, schema_names, _ = messages
    for topic, msgs in by_topic.items():
        if not topic.startswith("/"):
            continue
        schema = SCHEMAS[schema_names[topic][0]]
        jsonschema.Draft7Validator.check_schema(schema)
        for _, msg in msgs[:3]:
            jsonschema.validate(msg, schema)


def test_missing_mcap_is_an_input_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "mcap", None)
    with pytest.raises(InputError, match=r"formation-mpc\[mcap\]"):
        require_mcap()




def test_cli_export(cli, tmp_path):
    code, _, err = cli("run", "--export", "mcap", "--duration", "0.5")
    assert code == 2 and err.startswith("error: --export") and "--out" in err
    code, _, err = cli("run", "--export", "csv", "--out", str(tmp_path / "x"))
    assert code == 2 and "mcap" in err
    assert not (tmp_path / "x").exists()
    out = tmp_path / "run"
    code, _, err = cli(
        "run", "--duration", "0.5", "--export", "mcap", "--out", str(out)
    )
    assert code == 0, err
    with open(out / "run.mcap", "rb") as stream:
        stats = make_reader(stream).get_summary().statistics
    assert stats.message_count == 4 * (4 * 10 + 2) + 3 * 11 + 1
    with open(out / "run.mcap", "rb") as stream:
        metadata = {m.name: dict(m.metadata) for m in make_reader(stream).iter_metadata()}
    saved = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert json.loads(metadata["metrics"]["seed"]) == saved["seed"]
    assert json.loads(metadata["config"]["noise.seed"]) == saved["seed"]


def test_step_metrics_topic_against_direct_distances(run, messages):
    _, by_topic, schema_names, _ = messages
    assert schema_names["/metrics"][0] == "formation_mpc.StepMetrics"
    log, radius = run.log, run.scenario.settings.robot.radius_m
    nominal = run.scenario.settings.formation.spacing
    for k in (0, 9, log.steps):
        msg = by_topic["/metrics"][k][1]
        p = log.states[k, :, :2]
        n = p.shape[0]
        centre = [float(np.hypot(*(p[a] - p[b]))) for a in range(n) for b in range(a + 1, n)]
        assert msg["t"] == pytest.approx(log.t[k])
        assert msg["min_pair_distance_m"] == pytest.approx(min(centre), abs=1e-12)
        assert msg["clearance_m"] == pytest.approx(min(centre) - 2 * radius, abs=1e-12)
        sides = [abs(np.hypot(*(p[a] - p[b])) - nominal) for a, b in run.scenario.formation.side_pairs]
        assert msg["formation_deviation_max_m"] == pytest.approx(max(sides), abs=1e-12)
        assert msg["single_leader_weight"] == 1.0  # a single-leader run


def test_robot_footprints_in_the_scene(run, messages):
    _, by_topic, _, _ = messages
    radius = run.scenario.settings.robot.radius_m
    k = 5
    entities = by_topic["/robots"][k][1]["entities"]
    assert [e["id"] for e in entities] == [f"robot_{i}" for i in range(run.log.states.shape[1])]
    for i, entity in enumerate(entities):
        body = entity["cylinders"][0]
        assert (body["size"]["x"], body["size"]["y"]) == pytest.approx((2 * radius, 2 * radius))
        pos = body["pose"]["position"]
        np.testing.assert_allclose([pos["x"], pos["y"]], run.log.states[k, i, :2], atol=1e-12)
        start, tip = entity["lines"][0]["points"]
        heading = np.arctan2(tip["y"] - start["y"], tip["x"] - start["x"])
        assert abs(np.angle(np.exp(1j * (heading - run.log.states[k, i, 2])))) < 1e-9


def test_config_and_metrics_are_metadata(run, messages):
    _, by_topic, _, _ = messages
    metadata = by_topic["metadata"]
    assert set(metadata) == {"config", "metrics", "run"}
    config = metadata["config"]
    assert json.loads(config["mpc.horizon"]) == run.scenario.settings.mpc.horizon
    assert json.loads(config["robot.radius_m"]) == run.scenario.settings.robot.radius_m
    assert json.loads(config["weights.q"]) == list(run.scenario.settings.weights.q)
    metrics = {k: json.loads(v) for k, v in metadata["metrics"].items()}
    assert metrics["steps"] == run.metrics["steps"] and metrics["seed"] == run.metrics["seed"]
    assert metrics["formation_deviation_mean_m"] == run.metrics["formation_deviation_mean_m"]
    assert metadata["run"]["strategy"] == "single" and metadata["run"]["robots"] == "4"
