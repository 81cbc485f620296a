"""Oracle of locally-guided RHP (thesis ch. 6): features, dataset, numpy network, torch training,
and the smoke chain ground-truth -> oracle-dataset -> train-oracle through the real stages."""
import json

import numpy as np
import pytest

from pipeline import stage as st
from pipeline.config import ConfigError, compose
from pipeline.oracle import features
from pipeline.oracle.dataset import OutlierLimits, dataset_from_cycles, design_matrices, drop_outliers
from pipeline.oracle.network import OracleFormatError, OracleLayoutError, OracleNetwork, oracle_paths
from pipeline.oracle.training import OracleRegressor

SMALL = dict(hidden=(16, 16), lr=1e-3, epochs=15, batch_size=4, patience=50, progress=False)


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    """The smoke chain through the real stages (real IPOPT solves of the 3-step RHP)."""
    root = tmp_path_factory.mktemp("oracle") / "artifacts"
    cfg = compose(["experiment=smoke", f"paths.artifacts={root}", "progress=false", "parallel.n_jobs=1"])
    trained = st.run_by_name("train-oracle", cfg)
    store = st.store_of(cfg)
    ds = store.load("oracle-dataset", trained.manifest["inputs"]["oracle-dataset"], verify=True)
    gt = store.load("ground-truth", ds.manifest["inputs"]["ground-truth"], verify=True)
    return {"cfg": cfg, "trained": trained, "dataset": ds, "ground_truth": gt,
            "cycles": gt.read_table("cycles"), "df": ds.read_table("dataset")}


def _good(cycles):
    return cycles[cycles.success & cycles.verified].to_dict("records")


# --- the chain ----------------------------------------------------------------------------------
def test_smoke_chain(chain):
    cycles, df, trained = chain["cycles"], chain["df"], chain["trained"]
    assert set(cycles.prediction_steps) == {3} and set(cycles.method) == {"baseline"}
    assert set(cycles.split) == {"train"}
    m = chain["dataset"].manifest["metrics"]
    n_good = int((cycles.success & cycles.verified).sum())
    assert n_good > 0
    dropped = sum(f["outliers_dropped"] for f in m["per_family"].values())
    assert len(df) == n_good - dropped == m["rows"]
    assert m["rejected_unverified_cycles"] == len(cycles) - n_good
    assert set(df.origin) == {"ground_truth"}
    assert all(len(v) == 85 for v in df.inputs) and all(len(v) == 14 for v in df.outputs)
    layout = chain["dataset"].read_json("feature_layout.json")
    assert layout["layout_hash"] == features.layout_hash()
    assert [d["name"] for d in layout["inputs"]] == list(features.INPUT_NAMES)
    rmse = trained.read_json("validation_rmse.json")
    for fam in sorted(df.family.unique()):
        net = OracleNetwork.load(trained.path / f"oracle_{fam}.safetensors")
        assert net.meta["family"] == fam
        assert set(rmse[fam]["validation_rmse"]) == set(features.OUTPUT_NAMES)
        assert (trained.path / f"learning_curve_{fam}.png").stat().st_size > 1000
        X, _ = design_matrices(df[df.family == fam])
        assert net.predict(X).shape == (len(X), 14) and np.all(np.isfinite(net.predict(X[0])))
    assert "| alpha1 | 1 |" in (trained.path / "validation_rmse.md").read_text()


# --- features -----------------------------------------------------------------------------------
def test_round_trip_reproduces_the_cycle(chain):
    rows = _good(chain["cycles"])
    for r in rows:
        y = features.targets_from_cycle(r)
        lo = features.local_objective_from_outputs(y, r["stance_foot"], r["stance_patch_vertices"],
                                                   np.asarray(r["preview_patch_vertices"])[:12])
        assert np.allclose(lo["x_terminal"], r["x_terminal"], rtol=0, atol=1e-9)
        assert np.allclose(lo["footstep"], r["footstep"], rtol=0, atol=1e-9)
        assert np.allclose(lo["switching_times"], np.cumsum(r["phase_durations"]), rtol=0, atol=1e-9)
        assert np.allclose(features.phase_durations_from_switching_times(lo["switching_times"]),
                           r["phase_durations"], atol=1e-12)
        # the footstep lies on its landing patch: eq. 23 coefficients in [0, 1]
        assert np.all((y[9:11] > 0) & (y[9:11] < 1)), y[9:11]
        assert np.all(np.diff(y[11:14]) > 0)
        # the input's CoM, velocity and swing foot map back to the world values
        x = features.inputs_from_cycle(r)
        o, R = features.contact_frame(r["stance_foot"], r["stance_patch_vertices"])
        assert x[0] == (1.0 if r["swing_side"] == "R" else 0.0)
        assert np.allclose(o + R @ x[1:4], np.asarray(r["x_init"])[:3], atol=1e-12)
        assert np.allclose(o + R @ x[10:13], r["swing_foot"], atol=1e-12)
        # the stance foot is the frame's origin and sits on the stance patch plane (z = 0 in W_Sigma)
        stance_patch = x[13:25] if r["swing_side"] == "R" else x[25:37]
        assert np.allclose(stance_patch.reshape(4, 3)[:, 2], 0.0, atol=1e-9)


def test_frame_is_patch_rotation(chain):
    from pipeline.terrain import terrains_from_table

    store = st.store_of(chain["cfg"])
    terrains = store.load("terrains", chain["ground_truth"].manifest["inputs"]["terrains"])
    for t in terrains_from_table(terrains.read_table("patches")):
        for p in t.patches:
            assert np.allclose(features.patch_frame_rotation(p.vertices), p.rotation, atol=1e-12)


def _moved(r, yaw, shift):
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    pts = lambda a: ((np.asarray(a, float).reshape(-1, 3) @ Rz.T) + shift).reshape(-1)  # noqa: E731
    x = np.asarray(r["x_init"], float)
    xt = np.asarray(r["x_terminal"], float)
    out = dict(r)
    out["x_init"] = np.r_[pts(x[:3]), Rz @ x[3:6], Rz @ x[6:9]]
    out["x_terminal"] = np.r_[pts(xt[:3]), Rz @ xt[3:6], Rz @ xt[6:9]]
    for k in ("stance_foot", "swing_foot", "footstep", "stance_patch_vertices", "left_patch_vertices",
              "right_patch_vertices", "preview_patch_vertices"):
        out[k] = pts(r[k])
    return out


def test_inputs_invariant_to_rigid_yaw_and_translation(chain):
    rng = np.random.default_rng(3)
    for r in _good(chain["cycles"]):
        yaw, shift = rng.uniform(-np.pi, np.pi), rng.normal(size=3)
        m = _moved(r, yaw, shift)
        assert np.allclose(features.inputs_from_cycle(m), features.inputs_from_cycle(r), atol=1e-9)
        assert np.allclose(features.targets_from_cycle(m), features.targets_from_cycle(r), atol=1e-9)
        # a moved scene is not a moved frame: the world-frame CoM does change
        assert not np.allclose(m["x_init"][:3], r["x_init"][:3])


def _reflected(r):
    """The cycle of the world reflected in y -> -y: the other foot swings."""
    M = np.array([1.0, -1.0, 1.0])
    pts = lambda a: (np.asarray(a, float).reshape(-1, 3) * M).reshape(-1)  # noqa: E731
    patches = lambda a: (np.asarray(a, float).reshape(-1, 4, 3)[:, ::-1] * M).reshape(-1)  # noqa: E731
    state = lambda x: np.r_[pts(x[:3]), pts(x[3:6]), -pts(x[6:9])]  # noqa: E731 - L is a pseudo-vector
    out = dict(r)
    out["x_init"], out["x_terminal"] = state(np.asarray(r["x_init"], float)), state(np.asarray(r["x_terminal"], float))
    for k in ("stance_foot", "swing_foot", "footstep"):
        out[k] = pts(r[k])
    for k in ("stance_patch_vertices", "preview_patch_vertices"):
        out[k] = patches(r[k])
    out["left_patch_vertices"], out["right_patch_vertices"] = (patches(r["right_patch_vertices"]),
                                                               patches(r["left_patch_vertices"]))
    out["swing_side"] = "L" if r["swing_side"] == "R" else "R"
    return out


def test_mirror_is_the_features_of_the_reflected_scene(chain):
    rows = _good(chain["cycles"])
    X = np.array([features.inputs_from_cycle(r) for r in rows])
    Y = np.array([features.targets_from_cycle(r) for r in rows])
    Xm = np.array([features.inputs_from_cycle(_reflected(r)) for r in rows])
    Ym = np.array([features.targets_from_cycle(_reflected(r)) for r in rows])
    assert np.allclose(features.mirror_inputs(X), Xm, atol=1e-9)
    assert np.allclose(features.mirror_outputs(Y), Ym, atol=1e-9)
    assert np.array_equal(features.mirror_inputs(features.mirror_inputs(X)), X)
    assert np.allclose(features.mirror_outputs(features.mirror_outputs(Y)), Y, atol=1e-15)
    assert set(features.right_swings(Xm)) | set(features.right_swings(X)) == {True, False}
    assert np.array_equal(features.right_swings(Xm), ~features.right_swings(X))
    # not the identity: the lateral entries change
    assert not np.allclose(features.mirror_inputs(X), X)


def test_layout_hash_and_feature_errors():
    h = features.layout_hash()
    assert len(h) == 64 and h == features.layout_hash()
    assert len(features.LAYOUT["inputs"]) == 85 and len(features.LAYOUT["outputs"]) == 14
    with pytest.raises(ValueError, match="swing_side"):
        features.oracle_inputs(np.zeros(9), "X", np.zeros(3), np.zeros(3), np.eye(4, 3).ravel() + 1,
                               np.zeros(12), np.zeros(12), np.zeros(48))


# --- dataset ------------------------------------------------------------------------------------
def test_dataset_rejects_unverified_cycles(chain):
    cycles = chain["cycles"].copy()
    good = cycles.success & cycles.verified
    base = dataset_from_cycles(cycles, "ground_truth")
    assert len(base) == int(good.sum())
    i = int(np.flatnonzero(good.to_numpy())[0])
    bad = cycles.copy()
    bad.loc[bad.index[i], "verified"] = False  # converged, but the independent check failed
    df = dataset_from_cycles(bad, "augment-2")
    assert len(df) == len(base) - 1 and df.attrs["rejected_unverified"] == base.attrs["rejected_unverified"] + 1
    key = tuple(cycles.iloc[i][["terrain_id", "cycle"]])
    assert key not in set(zip(df.terrain_id, df.cycle))
    assert set(df.origin) == {"augment-2"}
    with pytest.raises(ConfigError, match="origin"):
        dataset_from_cycles(cycles, "dagger")


def test_outlier_filter_drops_beyond_limits(chain):
    df = dataset_from_cycles(chain["cycles"], "ground_truth")
    kept, n = drop_outliers(df)
    assert n + len(kept) == len(df)
    df = kept.reset_index(drop=True)  # rows within the limits; two of them pushed beyond below
    assert drop_outliers(df)[1] == 0
    bad = df.copy()
    out = list(bad.outputs[0])
    out[5] = 0.3  # terminal v_z above 0.225 m/s
    bad.at[0, "outputs"] = out
    inp = list(bad.inputs[1])
    inp[7] = -0.8  # initial L_x beyond 0.75
    bad.at[1, "inputs"] = inp
    kept, n = drop_outliers(bad)
    assert n == 2 and len(kept) == len(df) - 2
    _, n = drop_outliers(bad, OutlierLimits(vz=0.4, Lx=1.0))
    assert n == 0


# --- network and training -----------------------------------------------------------------------
def _fit(df, **kw):
    X, Y = design_matrices(df)
    return OracleRegressor(**{**SMALL, **kw}).fit(X, Y, df.terrain_id.to_numpy()), X


def test_numpy_forward_equals_torch(chain, tmp_path):
    import torch

    reg, X = _fit(chain["df"])
    with torch.no_grad():
        Xs = (X - reg.net_.input_mean) / reg.net_.input_std
        ref = reg.model_(torch.tensor(Xs, dtype=torch.float64)).numpy() * reg.net_.output_std + reg.net_.output_mean
    paths = reg.save(tmp_path, "moderate")
    net = OracleNetwork.load(paths["json"])
    for pred in (reg.predict(X), net.predict(X), np.stack([net.predict(x) for x in X])):
        assert np.allclose(pred, ref, rtol=1e-6, atol=1e-9 * np.abs(ref).max())
    meta = json.loads(paths["json"].read_text())
    assert meta["architecture"]["hidden"] == [16, 16] and meta["layout_hash"] == features.layout_hash()
    assert len(meta["learning_curve"]["validation_loss"]) == meta["metrics"]["epochs_run"]
    assert not any(p.suffix in (".pt", ".pkl", ".pickle") for p in tmp_path.iterdir())


def test_seeded_fits_give_identical_weights(chain):
    a, _ = _fit(chain["df"], seed=7)
    b, _ = _fit(chain["df"], seed=7)
    c, _ = _fit(chain["df"], seed=8)
    assert all(np.array_equal(u, v) for u, v in zip(a.net_.weights, b.net_.weights))
    assert a.history_["validation_loss"] == b.history_["validation_loss"]
    assert not all(np.array_equal(u, v) for u, v in zip(a.net_.weights, c.net_.weights))


def test_families_fitted_in_parallel_equal_sequential_fits(chain):
    """train-oracle fits the families as parallel tasks (2 workers): each family's weights are
    those of a fit of its rows alone in this process."""
    from pipeline.oracle.training import OracleConfig
    cfg = compose(["experiment=smoke", f"paths.artifacts={st.store_of(chain['cfg']).root}", "progress=false",
                   "parallel.n_jobs=2", "force=true"])
    trained = st.run_by_name("train-oracle", cfg)
    ocfg = OracleConfig(**{k: v for k, v in dict(cfg.oracle).items()})
    df = chain["df"]
    for fam, g in df.groupby("family"):
        X, Y = design_matrices(g)
        ref = OracleRegressor(**ocfg.regressor_kwargs(), progress=False).fit(X, Y, g.terrain_id.to_numpy())
        net = OracleNetwork.load(trained.path / f"oracle_{fam}.safetensors")
        assert all(np.array_equal(u, v) for u, v in zip(net.weights, ref.net_.weights))
        assert trained.manifest["metrics"]["families"][fam]["epochs_run"] == ref.history_["epochs_run"]


def test_near_constant_targets_are_standardised_by_the_floor(chain):
    """A target that barely varies (terminal L, t^1 at its bound) is divided by the configured
    floor, not by its own ~0 std; a varying target keeps its std."""
    df = chain["df"].copy()
    out = np.stack([np.asarray(o, float) for o in df.outputs])
    out[:, 6] = 1e-7 * np.arange(len(out))  # terminal_L_x: ~1e-7 kg m^2/s spread
    df["outputs"] = [o.tolist() for o in out]
    a, _ = _fit(df, target_std_floor=0.01)
    b, _ = _fit(df, target_std_floor=0.05)
    assert a.net_.output_std[6] == 0.01 and b.net_.output_std[6] == 0.05
    j = int(np.argmax(out.std(axis=0)))
    assert out.std(axis=0)[j] > 0.05 and a.net_.output_std[j] == b.net_.output_std[j] > 0.05


def test_validation_split_holds_out_whole_terrains(chain):
    reg, _ = _fit(chain["df"])
    df = chain["df"]
    val = set(reg.validation_terrains_)
    assert 1 <= len(val) < df.terrain_id.nunique()
    assert reg.metrics_["n_validation_rows"] == int(df.terrain_id.isin(val).sum())


def test_layout_mismatch_and_bad_files_are_refused(chain, tmp_path):
    reg, _ = _fit(chain["df"])
    paths = reg.save(tmp_path, "large")
    meta = json.loads(paths["json"].read_text())
    meta["layout_hash"] = "0" * 64
    paths["json"].write_text(json.dumps(meta))
    with pytest.raises(OracleLayoutError) as e:
        OracleNetwork.load(paths["safetensors"])
    assert "0" * 64 in str(e.value) and features.layout_hash() in str(e.value)
    # shapes that do not chain 85 -> ... -> 14, non-finite weights
    net = reg.network()
    with pytest.raises(OracleFormatError, match="layer 1"):
        OracleNetwork([net.weights[0], net.weights[1][:, :5]] + net.weights[2:], net.biases,
                      net.input_mean, net.input_std, net.output_mean, net.output_std)
    W = [w.copy() for w in net.weights]
    W[0][0, 0] = np.nan
    with pytest.raises(OracleFormatError, match="non-finite"):
        OracleNetwork(W, net.biases, net.input_mean, net.input_std, net.output_mean, net.output_std)
    # weights changed after saving: the recorded sha256 no longer matches
    p2 = reg.save(tmp_path / "b", "large")
    st_path, _ = oracle_paths(p2["json"])
    from safetensors.numpy import load_file, save_file
    t = load_file(str(st_path))
    t["layers.0.bias"] = t["layers.0.bias"] + 1
    save_file(t, str(st_path))
    with pytest.raises(OracleFormatError, match="sha256"):
        OracleNetwork.load(st_path)
    with pytest.raises(ValueError, match="shape"):
        net.predict(np.zeros(84))


# --- config -------------------------------------------------------------------------------------
@pytest.mark.parametrize("override, field", [
    ("ground_truth.prediction_steps=9", "ground_truth.prediction_steps"),
    ("ground_truth.families=[hilly]", "ground_truth.families"),
    ("ground_truth.split=dev", "ground_truth.split"),
    ("ground_truth.solver={tolerance:1e-4}", "ground_truth.solver"),
    ("oracle.dtype=float16", "oracle.dtype"),
    ("oracle.hidden=[]", "oracle.hidden"),
    ("oracle.target_std_floor=0", "oracle.target_std_floor"),
    ("oracle.ensemble=0", "oracle.ensemble"),
    ("oracle.symmetry=flip", "oracle.symmetry"),
    ("oracle.early_stopping=trimmed", "oracle.early_stopping"),
    ("oracle_dataset.outlier_limits.vx=-1", "oracle_dataset.outlier_limits.vx"),
])
def test_bad_config_names_the_field(tmp_path, override, field):
    cfg = compose(["experiment=smoke", f"paths.artifacts={tmp_path}", override])
    mods = st.registry()
    with pytest.raises(ConfigError, match=field.replace("[", r"\[")):
        st.validate(cfg, [mods[n].STAGE for n in ("ground-truth", "oracle-dataset", "train-oracle")], mods)


def test_ground_truth_rolls_out_only_its_split(chain):
    # the smoke terrains are all train terrains: asking for the test split finds none and says so
    cfg = compose(["experiment=smoke", f"paths.artifacts={chain['cfg'].paths.artifacts}", "progress=false",
                   "parallel.n_jobs=1", "ground_truth.split=test"])
    with pytest.raises(ConfigError, match="no test terrain"):
        st.run_by_name("ground-truth", cfg)
    patches = st.store_of(cfg).load("terrains", chain["ground_truth"].manifest["inputs"]["terrains"]).read_table("patches")
    train = set(patches[patches.split == "train"].terrain_id)
    assert set(chain["cycles"].terrain_id) <= train


def test_ground_truth_solver_settings_reach_its_solves_and_augments_expert(chain):
    from pipeline.oracle.dagger import AugmentConfig, recovery_tasks

    base = ["experiment=smoke", f"paths.artifacts={chain['cfg'].paths.artifacts}", "progress=false", "parallel.n_jobs=1"]
    # a value the solver refuses fails before any episode runs, naming the field
    with pytest.raises(ConfigError, match=r"ground_truth\.solver: solver\.tol"):
        st.run_by_name("ground-truth", compose(base + ["ground_truth.solver={tol:-1.0}"]))
    # 3 IPOPT iterations converge no cycle: the setting reached every solve of the stage
    with pytest.raises(RuntimeError, match="none of the .* cycles converged"):
        st.run_by_name("ground-truth", compose(base + ["ground_truth.solver={max_iter:3}", "ground_truth.rescue=[]"]))
    # augment's recoveries solve with the ground truth's own settings, as its manifest records them
    shared = {"solver": {"name": "ipopt", "tol": 1e-6, "max_iter": 500}, "rhp": {}}
    start = {"terrain_id": "t0", "cycle": 2, "x": [0.0] * 9, "foot_pos": {}, "foot_patch_index": {}}
    gt_cfg = {"method": "baseline", "prediction_steps": 3, "solver": {"tol": 1e-4}}
    ref = {"cycles": {}}
    task, = recovery_tasks([start], {"t0": []}, shared, gt_cfg, ref, AugmentConfig())
    assert task.params["solver"]["tol"] == 1e-4 and task.params["solver"]["max_iter"] == 500
    old, = recovery_tasks([start], {"t0": []}, shared, {"method": "baseline", "prediction_steps": 3}, ref,
                          AugmentConfig())
    assert old.params["solver"] == shared["solver"]  # a manifest from before the setting: unchanged


def test_oracle_weights_file_is_the_same_bytes_for_the_same_weights():
    """Identical runs give identical releases: the safetensors header is written with sorted keys."""
    import json as _json

    from safetensors.numpy import load_file

    from pipeline.oracle.network import canonical_safetensors

    t = {"layers.1.bias": np.arange(3.0), "layers.0.weight": np.ones((3, 2))}
    a = canonical_safetensors(t, {"format": "f", "family": "large", "layout_hash": "h"})
    b = canonical_safetensors(dict(reversed(list(t.items()))), {"layout_hash": "h", "family": "large", "format": "f"})
    assert a == b
    n = int.from_bytes(a[:8], "little")
    header = _json.loads(a[8:8 + n])
    assert list(header) == sorted(header) and list(header["__metadata__"]) == sorted(header["__metadata__"])
    import tempfile
    from pathlib import Path
    p = Path(tempfile.mkdtemp()) / "w.safetensors"
    p.write_bytes(a)
    np.testing.assert_array_equal(load_file(str(p))["layers.0.weight"], np.ones((3, 2)))


def test_a_folded_ensemble_predicts_the_mean_of_its_members():
    from pipeline.oracle.training import _fold_ensemble
    rng = np.random.default_rng(0)
    sizes = [features.N_INPUTS, 8, 6, features.N_OUTPUTS]
    members = [([rng.normal(size=(o, i)) for i, o in zip(sizes[:-1], sizes[1:])],
                [rng.normal(size=o) for o in sizes[1:]]) for _ in range(3)]
    ident = (np.zeros(features.N_INPUTS), np.ones(features.N_INPUTS), np.zeros(features.N_OUTPUTS),
             np.ones(features.N_OUTPUTS))
    X = rng.normal(size=(5, features.N_INPUTS))
    mean = np.mean([OracleNetwork(W, b, *ident).predict(X) for W, b in members], axis=0)
    W, b = _fold_ensemble(members)
    assert [w.shape[0] for w in W[:-1]] == [24, 18]
    np.testing.assert_allclose(OracleNetwork(W, b, *ident).predict(X), mean, rtol=1e-12, atol=1e-12)


def test_ensemble_fit_averages_members_trained_from_their_own_seeds(chain):
    df = chain["df"]
    g = df[df.family == df.family.iloc[0]]
    X, Y = design_matrices(g)
    one = OracleRegressor(**SMALL).fit(X, Y, g.terrain_id.to_numpy())
    two = OracleRegressor(**SMALL, ensemble=2).fit(X, Y, g.terrain_id.to_numpy())
    assert [w.shape[0] for w in two.net_.weights[:-1]] == [32, 32]
    assert len(two.history_["member_best_epochs"]) == 2 and two.metrics_["ensemble"] == 2
    # member 0 is the single network: the first block of the folded first layer is its layer
    np.testing.assert_array_equal(two.net_.weights[0][:16], one.net_.weights[0])
    assert not np.allclose(two.predict(X), one.predict(X))


def _members(rng, k, sizes):
    return [([rng.normal(size=(o, i)) for i, o in zip(sizes[:-1], sizes[1:])],
             [rng.normal(size=o) for o in sizes[1:]]) for _ in range(k)]


def test_ensemble_spread_is_the_members_disagreement_on_standardised_outputs():
    from pipeline.oracle.training import _fold_ensemble
    rng = np.random.default_rng(1)
    sizes = [features.N_INPUTS, 8, 6, features.N_OUTPUTS]
    mu_x, sd_x = rng.normal(size=features.N_INPUTS), rng.uniform(0.5, 2, features.N_INPUTS)
    mu_y, sd_y = rng.normal(size=features.N_OUTPUTS), rng.uniform(0.5, 2, features.N_OUTPUTS)
    X = rng.normal(size=(7, features.N_INPUTS))
    members = _members(rng, 3, sizes)
    W, b = _fold_ensemble(members)
    es = {"members": 3, "member_output_biases": [m[1][-1].tolist() for m in members],
          "validation_quantiles": {"0.9": 1.0}}
    net = OracleNetwork(W, b, mu_x, sd_x, mu_y, sd_y, meta={"ensemble_spread": es})
    # each member on its own, in standardised output units
    outs = np.array([(OracleNetwork(Wm, bm, mu_x, sd_x, mu_y, sd_y).predict(X) - mu_y) / sd_y for Wm, bm in members])
    y, s = net.predict_with_spread(X)
    np.testing.assert_allclose(y, net.predict(X), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(s, outs.std(axis=0).mean(axis=1), rtol=1e-10, atol=1e-12)
    y1, s1 = net.predict_with_spread(X[0])
    assert y1.shape == (features.N_OUTPUTS,) and s1 == pytest.approx(s[0])
    # identical members agree everywhere: no spread
    same = [members[0]] * 3
    W2, b2 = _fold_ensemble(same)
    es2 = dict(es, member_output_biases=[members[0][1][-1].tolist()] * 3)
    assert np.allclose(OracleNetwork(W2, b2, mu_x, sd_x, mu_y, sd_y, meta={"ensemble_spread": es2})
                       .predict_with_spread(X)[1], 0.0, atol=1e-12)
    # a wrong member bias is a different ensemble: the spread changes
    es3 = dict(es, member_output_biases=(np.array(es["member_output_biases"]) + 0.5 * np.eye(3, features.N_OUTPUTS)).tolist())
    assert not np.allclose(OracleNetwork(W, b, mu_x, sd_x, mu_y, sd_y, meta={"ensemble_spread": es3})
                           .predict_with_spread(X)[1], s)


def test_ensemble_spread_errors_name_what_is_missing():
    from pipeline.oracle.network import EnsembleSpread
    rng = np.random.default_rng(2)
    sizes = [features.N_INPUTS, 4, features.N_OUTPUTS]
    W, b = _members(rng, 1, sizes)[0]
    ident = (np.zeros(features.N_INPUTS), np.ones(features.N_INPUTS), np.zeros(features.N_OUTPUTS),
             np.ones(features.N_OUTPUTS))
    with pytest.raises(OracleFormatError, match="no members to compare"):
        OracleNetwork(W, b, *ident).predict_with_spread(np.zeros(features.N_INPUTS))
    with pytest.raises(OracleFormatError, match="ensemble_spread"):  # 4 hidden units do not split into 3 members
        OracleNetwork(W, b, *ident, meta={"ensemble_spread": {"members": 3, "member_output_biases": np.zeros((3, 14)),
                                                              "validation_quantiles": {}}})
    es = EnsembleSpread(2, np.zeros((2, 14)), {"0.9": 0.3})
    assert es.threshold(0.9) == 0.3
    with pytest.raises(OracleFormatError, match=r"rhp.gate_quantile.*0.9"):
        es.threshold(0.95)


def test_an_ensemble_fit_stores_its_spread_and_a_saved_oracle_keeps_it(chain, tmp_path):
    from pipeline.oracle.network import SPREAD_QUANTILES
    df = chain["df"]
    g = df[df.family == df.family.iloc[0]]
    X, Y = design_matrices(g)
    reg = OracleRegressor(**SMALL, ensemble=2).fit(X, Y, g.terrain_id.to_numpy())
    es = reg.net_.ensemble_spread
    q = [es.threshold(a) for a in SPREAD_QUANTILES]
    assert es.members == 2 and q == sorted(q) and q[0] > 0
    reg.save(tmp_path, "large")
    back = OracleNetwork.load(tmp_path / "oracle_large.safetensors")
    np.testing.assert_array_equal(back.predict_with_spread(X)[1], reg.net_.predict_with_spread(X)[1])
    assert OracleRegressor(**SMALL).fit(X, Y, g.terrain_id.to_numpy()).net_.ensemble_spread is None


def test_a_mirror_oracle_predicts_the_reflected_scene_reflected(chain, tmp_path):
    df = chain["df"]
    g = df[df.family == df.family.iloc[0]]
    X, Y = design_matrices(g)
    assert set(features.right_swings(X)) == {True, False}
    reg = OracleRegressor(**SMALL, ensemble=2, symmetry="mirror").fit(X, Y, g.terrain_id.to_numpy())
    net = reg.network()
    # one function for both swing sides: a reflected input gives the reflected output
    np.testing.assert_allclose(net.predict(features.mirror_inputs(X)), features.mirror_outputs(net.predict(X)),
                               rtol=0, atol=1e-12)
    y_one, s_one = net.predict_with_spread(X[0])
    np.testing.assert_allclose(y_one, net.predict(X[0]), rtol=0, atol=1e-12)
    _, s_ref = net.predict_with_spread(features.mirror_inputs(X[:1]))
    assert abs(s_ref[0] - s_one) < 1e-12
    # the single-row path equals the batch path on both sides
    i = int(np.flatnonzero(features.right_swings(X))[0])
    np.testing.assert_allclose(net.predict(X[i]), net.predict(X)[i], rtol=0, atol=1e-12)
    reg.save(tmp_path, "large")
    back = OracleNetwork.load(tmp_path / "oracle_large.safetensors")
    assert back.symmetry == "mirror" and json.loads((tmp_path / "oracle_large.json").read_text())["symmetry"] == "mirror"
    np.testing.assert_array_equal(back.predict(X), net.predict(X))
    # without the mirror the same weights are another function of the right swings
    plain = OracleNetwork(net.weights, net.biases, net.input_mean, net.input_std, net.output_mean, net.output_std)
    right = features.right_swings(X)
    np.testing.assert_array_equal(plain.predict(X[~right]), net.predict(X[~right]))
    assert not np.allclose(plain.predict(X[right]), net.predict(X[right]))
    with pytest.raises(OracleFormatError, match="symmetry"):
        OracleNetwork(net.weights, net.biases, net.input_mean, net.input_std, net.output_mean, net.output_std,
                      meta={"symmetry": "flip"})


def test_median_early_stopping_is_not_stopped_by_one_far_held_out_row():
    """One held-out row whose target lies opposite the true function (as a recovery from a rare
    LG state can): the MSE early stopping keeps an early, barely trained network; the median one
    trains on and fits the other held-out rows far better."""
    from pipeline.oracle.training import split_by_group
    rng = np.random.default_rng(3)
    groups = np.repeat([f"t{i}" for i in range(10)], 12)
    X = rng.normal(size=(len(groups), features.N_INPUTS))
    Y = X[:, :features.N_OUTPUTS] @ rng.normal(size=(features.N_OUTPUTS, features.N_OUTPUTS)) * 0.1
    val = split_by_group(groups, 0.2, 0)
    far = np.flatnonzero(val)[0]
    Y[far] = Y.mean(axis=0) - 50.0 * (Y[far] - Y.mean(axis=0))  # learning the function moves away from it
    clean = val.copy()
    clean[far] = False
    kw = dict(SMALL, epochs=80, patience=80)
    err = {}
    for how in ("mean", "median"):
        reg = OracleRegressor(**kw, early_stopping=how).fit(X, Y, groups)
        err[how] = (float(np.sqrt(np.mean((reg.predict(X[clean]) - Y[clean]) ** 2))), reg.metrics_["best_epoch"])
        assert reg.metrics_["early_stopping"] == how
    assert err["mean"][1] < 10 <= err["median"][1], err  # best epochs
    assert err["median"][0] < 0.8 * err["mean"][0], err
