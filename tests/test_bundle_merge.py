"""`uavctl bundle merge`: several per-agent MLP bundles as one whose Q is the mean of theirs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.bundle_helpers import random_bundle
from uavctl.policy import load_bundle
from uavctl.policy.bundle import BundleError
from uavctl.train.export import merge_bundles, merge_weights

SCENARIO = "scenarios/paper.toml"


_bundle = random_bundle


@pytest.mark.parametrize("activation", ["relu", "tanh"])
def test_the_merged_q_is_the_mean_of_the_members(tmp_path: Path, activation: str) -> None:
    paths = [
        _bundle(tmp_path / f"m{k}", k, hidden, activation=activation)
        for k, hidden in enumerate([(8, 6), (5, 7), (8, 6)])
    ]
    out = merge_bundles(paths, tmp_path / "merged", ["uavctl", "bundle", "merge"])
    merged = load_bundle(out, n_uavs=4)
    members = [load_bundle(p) for p in paths]
    assert merged.network.hidden_sizes == (21, 19)
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1.0, 1.0, (4, merged.network.obs_dim)).astype(np.float32)
    want = np.mean([m.q_values(obs) for m in members], axis=0)
    np.testing.assert_allclose(merged.q_values(obs), want, rtol=1e-5, atol=1e-6)
    record = merged.metadata["ensemble"]
    assert [m["path"] for m in record["members"]] == [str(p) for p in paths]
    assert record["members"][1]["command"] == ["uavctl", "train", "--seed", "1"]
    assert record["members"][2]["training_wall_s"] == 20.0
    assert merged.metadata["results"] == {}  # measured afterwards, never copied


def test_merge_weights_is_block_diagonal_so_members_do_not_mix() -> None:
    rng = np.random.default_rng(1)

    def mlp() -> list[tuple[np.ndarray, np.ndarray]]:
        shapes = [(3, 4), (4, 4), (4, 2)]
        return [
            (rng.normal(size=(1, a, b)).astype(np.float32), np.zeros((1, b), np.float32))
            for a, b in shapes
        ]

    w = merge_weights([mlp(), mlp()])
    hidden = w[1][0][0]
    assert not hidden[:4, 4:].any() and not hidden[4:, :4].any()


def test_merge_refuses_members_that_see_differently(tmp_path: Path) -> None:
    a = _bundle(tmp_path / "a", 1, (8, 6))
    b = _bundle(tmp_path / "b", 2, (8, 6), encoding=("ego", 1))
    with pytest.raises(BundleError, match=r"field observation = .* is not"):
        merge_bundles([a, b], tmp_path / "out")
    c = _bundle(tmp_path / "c", 3, (8, 6), initial_uav_xy_m=[[0.0, 0.0]] * 4)
    with pytest.raises(BundleError, match="field initial_uav_xy_m"):
        merge_bundles([a, c], tmp_path / "out")
    d = _bundle(tmp_path / "d", 4, (8,))
    with pytest.raises(BundleError, match="depths differ"):
        merge_bundles([a, d], tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_bundle_merge_cli_writes_a_bundle_and_never_overwrites(tmp_path: Path) -> None:
    a, b = _bundle(tmp_path / "a", 1, (8, 6)), _bundle(tmp_path / "b", 2, (8, 6))
    out = tmp_path / "merged"
    cmd = [sys.executable, "-m", "uavctl", "bundle", "merge", str(a), str(b), "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((out / "policy.json").read_text())
    assert doc["command"][:3] == ["uavctl", "bundle", "merge"]
    before = (out / "policy.json").read_bytes()
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert again.returncode == 2 and "exists and is not empty" in again.stderr
    assert (out / "policy.json").read_bytes() == before


def test_a_merged_bundle_acts_through_its_blocks(tmp_path: Path) -> None:
    """A merged bundle keeps its members' hidden blocks (`BlockMLP`): the same Q-values as the
    dense block-diagonal matmul, from 1/K of the hidden weights; members of unequal widths, or
    weights with anything outside the blocks (a fine-tune after merging), use the dense path."""
    from uavctl.policy.bundle import BlockMLP, mlp_forward

    paths = [_bundle(tmp_path / f"m{k}", k, (8, 6, 6)) for k in range(3)]
    merged = load_bundle(merge_bundles(paths, tmp_path / "merged"))
    assert merged._blocks is not None and merged._blocks[1].n_members == 3
    assert [w.shape for w, _ in merged._blocks[1].hidden] == [(4, 3, 8, 6), (4, 3, 6, 6)]
    rng = np.random.default_rng(2)
    for _ in range(50):
        obs = rng.uniform(-1.0, 1.0, (4, merged.network.obs_dim)).astype(np.float32)
        dense = mlp_forward(merged.weights, "relu", obs[:, None, :])[:, 0, :]
        np.testing.assert_allclose(merged.q_values(obs), dense, rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(merged.act(obs), dense.argmax(axis=1))
    uneven = [_bundle(tmp_path / f"u{k}", k, hidden) for k, hidden in enumerate([(8, 6), (5, 7)])]
    assert load_bundle(merge_bundles(uneven, tmp_path / "uneven"))._blocks is None
    touched = [(w.copy(), b.copy()) for w, b in merged.weights]
    touched[1][0][0, 0, -1] = 0.5  # one weight outside the blocks
    assert BlockMLP.from_weights(touched, 3) is None
    merged.weights = touched  # what online learning does: the dense path from now on
    obs = rng.uniform(-1.0, 1.0, (4, merged.network.obs_dim)).astype(np.float32)
    want = mlp_forward(touched, "relu", obs[:, None, :])[:, 0, :]
    np.testing.assert_array_equal(merged.q_values(obs), want)
    assert load_bundle(paths[0])._blocks is None  # a single member: no blocks


def test_a_merged_bundle_stores_its_hidden_layers_as_blocks(tmp_path: Path) -> None:
    """Equal members: the hidden layers go to disk as their diagonal blocks only, and load back
    to the dense block-diagonal layers exactly (the same Q-values as the dense weights)."""
    from safetensors.numpy import load_file

    from uavctl.policy.bundle import mlp_forward

    paths = [_bundle(tmp_path / f"m{k}", k, (8, 8, 8)) for k in range(4)]
    out = merge_bundles(paths, tmp_path / "merged", ["uavctl", "bundle", "merge"])
    doc = json.loads((out / "policy.json").read_text())
    assert doc["weights"]["hidden_blocks"] == 4
    tensors = load_file(str(out / "weights.safetensors"))
    assert {"layers.1.weight_blocks", "layers.2.weight_blocks"} <= set(tensors)
    assert "layers.1.weight" not in tensors and tensors["layers.1.weight_blocks"].shape == (
        4,
        4,
        8,
        8,
    )
    merged = load_bundle(out, n_uavs=4)
    dense = merge_weights([load_bundle(p).weights for p in paths])
    for (w, b), (w_want, b_want) in zip(merged.weights, dense, strict=True):
        assert w.tobytes() == w_want.tobytes() and b.tobytes() == b_want.tobytes()
    obs = np.random.default_rng(2).uniform(-1, 1, (4, 1, merged.network.obs_dim))
    want = mlp_forward(dense, "relu", obs.astype(np.float32))[:, 0]
    np.testing.assert_allclose(merged.q_values(obs[:, 0]), want, rtol=1e-5, atol=1e-6)
    # unequal members have no equal blocks: stored dense, as before
    uneven = [_bundle(tmp_path / f"u{k}", k, h) for k, h in enumerate([(8, 6), (5, 7)])]
    out2 = merge_bundles(uneven, tmp_path / "uneven", ["uavctl", "bundle", "merge"])
    assert "hidden_blocks" not in json.loads((out2 / "policy.json").read_text())["weights"]


@pytest.mark.parametrize("value", [1, 3, "4", True])
def test_a_bad_hidden_blocks_field_is_refused_naming_it(tmp_path: Path, value: object) -> None:
    paths = [_bundle(tmp_path / f"m{k}", k, (8, 8)) for k in range(4)]
    out = merge_bundles(paths, tmp_path / "merged", ["uavctl", "bundle", "merge"])
    doc = json.loads((out / "policy.json").read_text())
    doc["weights"]["hidden_blocks"] = value
    (out / "policy.json").write_text(json.dumps(doc))
    with pytest.raises(BundleError, match=r"weights\.hidden_blocks"):
        load_bundle(out)


def test_repack_writes_an_old_dense_merge_as_blocks_with_its_results(tmp_path: Path) -> None:
    """A merged bundle stored dense (as before the blocks) repacks to the same weights,
    metadata and results, smaller, and says so."""
    from uavctl.policy.bundle import save_bundle
    from uavctl.train.export import repack_bundle

    paths = [_bundle(tmp_path / f"m{k}", k, (16, 16)) for k in range(4)]
    merged = load_bundle(merge_bundles(paths, tmp_path / "merged", ["uavctl", "bundle", "merge"]))
    meta = {k: v for k, v in merged.metadata.items() if k not in ("ensemble", "weights")}
    meta["results"] = {"mean_sum_rate_bps": 1.0}
    old = save_bundle(tmp_path / "old", merged.network, merged.observation, merged.weights, meta)
    doc = json.loads((old / "policy.json").read_text())
    assert "hidden_blocks" not in doc["weights"]
    doc["ensemble"] = merged.metadata["ensemble"]  # the old format: dense, members listed
    (old / "policy.json").write_text(json.dumps(doc))
    command = ["uavctl", "bundle", "repack", str(old), "--out", "new"]
    new = repack_bundle(old, tmp_path / "new", command)
    got = json.loads((new / "policy.json").read_text())
    assert got["weights"]["hidden_blocks"] == 4
    assert got["results"] == {"mean_sum_rate_bps": 1.0} and got["ensemble"] == doc["ensemble"]
    assert got["repacked"] == {
        "command": command,
        "weights_sha256_before": doc["weights"]["sha256"],
    }
    saved = (old / "weights.safetensors").stat().st_size - (
        new / "weights.safetensors"
    ).stat().st_size
    zeros = 4 * (64 * 64 - 4 * 16 * 16) * 4  # agents × off-block entries × float32 bytes
    assert zeros - 200 <= saved <= zeros  # (the header names the tensors a little differently)
    for (w, b), (w_old, b_old) in zip(load_bundle(new).weights, merged.weights, strict=True):
        assert w.tobytes() == w_old.tobytes() and b.tobytes() == b_old.tobytes()
    with pytest.raises(FileExistsError):
        repack_bundle(old, tmp_path / "new")


def test_bundle_repack_cli_in_place(tmp_path: Path) -> None:
    paths = [_bundle(tmp_path / f"m{k}", k, (8, 8)) for k in range(2)]
    merged = merge_bundles(paths, tmp_path / "merged", ["uavctl", "bundle", "merge"])
    before = load_bundle(merged).weights
    cli = [sys.executable, "-m", "uavctl", "bundle", "repack", str(merged)]
    done = subprocess.run(cli, capture_output=True, text=True)
    assert done.returncode == 2 and "--out" in done.stderr  # one of --out / --in-place
    done = subprocess.run([*cli, "--in-place"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    doc = json.loads((merged / "policy.json").read_text())
    assert doc["name"] == "merged" and doc["repacked"]["command"][-1] == "--in-place"
    for (w, _), (w_old, _) in zip(load_bundle(merged).weights, before, strict=True):
        assert w.tobytes() == w_old.tobytes()


def test_merging_a_merged_bundle_weighs_each_of_its_members_once(tmp_path: Path) -> None:
    """merge(merge(A, B), C) is merge(A, B, C): the merged bundle is split into its members
    (from the hidden sizes its policy.json records), so A, B and C each weigh 1/3, not A and B
    1/4 each and C 1/2; a merged bundle fine-tuned since (dense) counts as one member."""
    import json

    from uavctl.policy.bundle import POLICY_JSON, save_bundle

    a, b, c = (_bundle(tmp_path / n, k, h) for k, (n, h) in enumerate(
        [("a", (8, 6)), ("b", (5, 7)), ("c", (8, 6))]))  # fmt: skip
    ab = merge_bundles([a, b], tmp_path / "ab")
    abc = load_bundle(merge_bundles([ab, c], tmp_path / "abc"), n_uavs=4)
    direct = load_bundle(merge_bundles([a, b, c], tmp_path / "direct"), n_uavs=4)
    members = [load_bundle(p) for p in (a, b, c)]
    rng = np.random.default_rng(5)
    for _ in range(16):
        obs = rng.uniform(-1.0, 1.0, (4, abc.network.obs_dim)).astype(np.float32)
        want = np.mean([m.q_values(obs) for m in members], axis=0)
        np.testing.assert_allclose(abc.q_values(obs), want, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(abc.q_values(obs), direct.q_values(obs), rtol=1e-5, atol=1e-5)
    assert abc.network.hidden_sizes == direct.network.hidden_sizes == (21, 19)
    listed = abc.metadata["ensemble"]["members"]
    assert [m["path"] for m in listed] == [str(a), str(b), str(c)]
    assert [m.get("via", {}).get("path") for m in listed] == [str(ab), str(ab), None]
    # dense since the merge (one weight outside the blocks): one member again, as before
    ab_json = json.loads((Path(ab) / POLICY_JSON).read_text())
    tuned = load_bundle(ab)
    touched = [(w.copy(), bias.copy()) for w, bias in tuned.weights]
    touched[1][0][0, 0, -1] = 0.25
    meta = {k: v for k, v in ab_json.items() if k in ("step_m", "scenario", "initial_uav_xy_m")}
    meta["ensemble"] = ab_json["ensemble"]
    dense = save_bundle(tmp_path / "ab-tuned", tuned.network, tuned.observation, touched, meta)
    two = load_bundle(merge_bundles([dense, c], tmp_path / "two"), n_uavs=4)
    want = (load_bundle(dense).q_values(obs) + members[2].q_values(obs)) / 2
    np.testing.assert_allclose(two.q_values(obs), want, rtol=1e-5, atol=1e-5)
    assert len(two.metadata["ensemble"]["members"]) == 2
    # a member twice (directly, or inside a merged bundle) would weigh twice: refused
    with pytest.raises(BundleError, match=r"member .*/a is .*/a \(inside .*/ab\) again"):
        merge_bundles([ab, a], tmp_path / "twice")
    # a merge of merges keeps where each member came from, nested
    d = _bundle(tmp_path / "d", 3, (8, 6))
    abcd = load_bundle(merge_bundles([abc.path, d], tmp_path / "abcd"))
    abc_listed = abcd.metadata["ensemble"]["members"]
    assert abc_listed[0]["via"]["path"] == str(abc.path)
    assert abc_listed[0]["via"]["via"]["path"] == str(ab)
    assert "via" not in abc_listed[2]["via"]  # c was a direct member of abc
    with pytest.raises(BundleError, match="each member once"):
        merge_bundles([c, c], tmp_path / "twice-direct")


def test_a_one_hidden_layer_merge_counts_as_one_member(tmp_path: Path) -> None:
    """With one hidden layer nothing shows whether a merged bundle was fine-tuned since (no
    hidden-to-hidden blocks to check), so it is not split: its weights are kept as they are."""
    from uavctl.policy.bundle import POLICY_JSON, save_bundle

    a, b, c = (_bundle(tmp_path / n, k, (6,)) for k, n in enumerate("abc"))
    ab = merge_bundles([a, b], tmp_path / "ab")
    doc = json.loads((Path(ab) / POLICY_JSON).read_text())
    tuned = load_bundle(ab)
    changed = [(w + np.float32(0.1), bias) for w, bias in tuned.weights]  # "fine-tuned"
    meta = {k: v for k, v in doc.items() if k in ("step_m", "scenario", "initial_uav_xy_m")}
    meta["ensemble"] = doc["ensemble"]
    tuned_path = save_bundle(tmp_path / "ab-tuned", tuned.network, tuned.observation, changed,
                             meta)  # fmt: skip
    merged = load_bundle(merge_bundles([tuned_path, c], tmp_path / "out"), n_uavs=4)
    assert [m["path"] for m in merged.metadata["ensemble"]["members"]] == [str(tuned_path), str(c)]
    obs = np.random.default_rng(2).uniform(-1, 1, (4, merged.network.obs_dim)).astype(np.float32)
    want = (load_bundle(tuned_path).q_values(obs) + load_bundle(c).q_values(obs)) / 2
    np.testing.assert_allclose(merged.q_values(obs), want, rtol=1e-5, atol=1e-5)
    # and so a member of the original merge given beside it is not taken for a duplicate
    merge_bundles([tuned_path, a], tmp_path / "with-a")


def test_a_guarded_bundle_is_refused_as_a_member(tmp_path: Path) -> None:
    """The merged bundle has no action filter, so a guarded member would fly unguarded in it."""
    from uavctl.train.export import guard_bundle

    a, b = (_bundle(tmp_path / n, k, (8, 6), encoding=("ego", 3)) for k, n in enumerate("ab"))
    guarded = guard_bundle(a, tmp_path / "a-guard", 0.5)
    with pytest.raises(BundleError, match=r"a-guard/policy.json: field action_filter = .*"
                                          r"merge the unguarded bundles"):  # fmt: skip
        merge_bundles([guarded, b], tmp_path / "out")
    assert not (tmp_path / "out").exists()
