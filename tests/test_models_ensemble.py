"""Ensembles of latent models (``vcnode.models.ensemble``): the stacked system is the members'
systems side by side, the decoded state their average and the Jacobian that average's; a
manifest that is missing, malformed or mixes systems gives one readable ``CheckpointError``;
the shipped ensemble swings a nominal pendulum up and holds it, also through
``evaluate control``."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vcnode.models.checkpoint import CheckpointError
from vcnode.models.ensemble import EnsemblePredictor, load_ensemble, load_predictor
from vcnode.models.predictor import Predictor
from vcnode.mpc.closed_loop import run_batch
from vcnode.mpc.excitation import EnergyPumpExcitation
from vcnode.mpc.pendulum.success import success_strict
from vcnode.mpc.tasks import latent_mpc
from vcnode.systems import get_system


@pytest.fixture(scope="module")
def ensemble_dir(shipped_model_dir) -> Path:
    """The shipped ensemble's folder, beside the shipped model."""
    return shipped_model_dir.parent / "mujoco-pendulum-vcnodeti-ensemble"


@pytest.fixture(scope="module")
def shipped_ensemble(ensemble_dir):
    return load_ensemble(ensemble_dir)


def _window(seed=0, batch=3):
    rng = np.random.default_rng(seed)
    theta = rng.uniform(-np.pi, np.pi, (batch, 30))
    speed = rng.uniform(-3, 3, (batch, 30))
    x = np.stack([np.cos(theta), np.sin(theta), speed], axis=-1)
    u = rng.uniform(-2, 2, (batch, 30, 1))
    return x, u


def test_the_stacked_system_is_the_members_side_by_side(shipped_ensemble):
    ens = shipped_ensemble
    assert len(ens.members) == 3 and ens.latent_dim == sum(m.latent_dim for m in ens.members)
    x, u = _window()
    ident = ens.identify(x, u)
    cuts = ens.cuts
    for k, member in enumerate(ens.members):
        own = member.identify(x, u)
        blk = slice(cuts[k], cuts[k + 1])
        np.testing.assert_allclose(ident.A_d[:, blk, blk], own.A_d, atol=1e-6)
        np.testing.assert_allclose(ident.B_d[:, blk], own.B_d, atol=1e-6)
        np.testing.assert_allclose(ident.o_d[:, blk], own.o_d, atol=1e-6)
        rest = np.ones(ens.latent_dim, dtype=bool)
        rest[blk] = False
        assert np.all(ident.A_d[:, blk][:, :, rest] == 0) and np.all(ident.A_d[:, rest][:, :, blk] == 0)
    lam = np.sort_complex(np.concatenate([m.identify(x, u).eigenvalues for m in ens.members], axis=1))
    np.testing.assert_allclose(np.sort_complex(ident.eigenvalues), lam, atol=1e-5)
    assert np.all(np.diff(np.abs(ident.eigenvalues), axis=1) <= 1e-6)  # |λ| descending


def test_decoding_averages_the_members_and_the_jacobian_is_its_derivative(shipped_ensemble):
    ens = shipped_ensemble
    x = _window(1, 4)[0][:, 0]
    z = ens.encode(x)
    parts = [m.decode(m.encode(x)) for m in ens.members]
    np.testing.assert_allclose(ens.decode(z), np.mean(parts, axis=0), atol=1e-6)
    jac = ens.decoder_jacobian(z)  # (4, 3, nz)
    assert jac.shape == (4, 3, ens.latent_dim)
    eps = 1e-2
    for i in (0, 5, ens.latent_dim - 1):
        dz = np.zeros(ens.latent_dim, dtype=np.float32)
        dz[i] = eps
        fd = (ens.decode(z + dz) - ens.decode(z - dz)) / (2 * eps)
        np.testing.assert_allclose(jac[..., i], fd, atol=2e-3, rtol=0.05)


def test_an_ensemble_of_one_member_is_the_member(shipped_predictor):
    single = shipped_predictor
    ens = EnsemblePredictor([single])
    x, u = _window(2)
    a, b = ens.identify(x, u), single.identify(x, u)
    np.testing.assert_array_equal(a.A_d, b.A_d)
    z = ens.encode(x[:, -1])
    np.testing.assert_array_equal(ens.decode(z), single.decode(z))
    np.testing.assert_array_equal(ens.decoder_jacobian(z), single.decoder_jacobian(z))


def _write(folder: Path, spec) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "ensemble.json").write_text(spec if isinstance(spec, str) else json.dumps(spec))
    return folder


def test_bad_manifests_give_one_readable_error(tmp_path, shipped_model_dir):
    spiral = shipped_model_dir.parent / "spiral-vcnodeti"  # a model of another system
    good = {"format": "vcnode-ensemble", "format_version": 1, "members": [str(shipped_model_dir)]}
    cases = [
        ("{not json", "not readable JSON"),
        ({**good, "format": "something-else"}, "not a vcnode ensemble"),
        ({**good, "format_version": 7}, "format_version 7"),
        ({**good, "members": []}, "non-empty list"),
        ({**good, "members": [str(tmp_path / "nowhere")]}, "not found"),
        ({**good, "members": [str(shipped_model_dir), str(spiral)]}, "one system"),
    ]
    for i, (spec, needle) in enumerate(cases):
        folder = _write(tmp_path / f"e{i}", spec)
        with pytest.raises(CheckpointError, match=needle):
            load_ensemble(folder)
    # a member path is relative to the ensemble's folder
    copy = tmp_path / "models" / "member"
    shutil.copytree(shipped_model_dir, copy)
    ens = load_predictor(_write(tmp_path / "models" / "ens", {**good, "members": ["../member"]}))
    assert isinstance(ens, EnsemblePredictor) and ens.latent_dim == Predictor.load(copy).latent_dim
    assert isinstance(load_predictor(shipped_model_dir), Predictor)


@pytest.mark.closed_loop
def test_the_shipped_ensemble_swings_a_nominal_pendulum_up_from_hanging_down(shipped_ensemble):
    # an ensemble has no single embedding to shift (vcnode.mpc.pendulum.embedding_shift)
    ctrl = latent_mpc(shipped_ensemble, settings=dict(embedding_shift=0.0))
    nominal, down = np.array([[10.0, 1.0, 1.0]]), np.array([[np.pi, 0.0]])  # (g, m, l); (θ, θ̇) hanging at rest
    ep = run_batch(get_system("mujoco-pendulum"), nominal, down, ctrl, steps=200,
                   excitation=EnergyPumpExcitation())
    final = f"final |θ| {np.abs(ep.theta[0, -50:]).max():.3f}, return {ep.returns[0]:.1f}"
    assert success_strict(ep.theta, ep.state[..., 1])[0], final
    assert not ep.used_safe_action[0, 30:].any()


@pytest.mark.cli
def test_evaluate_control_takes_an_ensemble_folder(ensemble_dir):
    repo = ensemble_dir.parents[2]
    env = dict(os.environ, MUJOCO_GL="egl")
    cli = [sys.executable, "-m", "app.cli", "evaluate", "control", "--model", str(ensemble_dir),
           "--instances", "2", "--controllers", "vcnode", "--starts", "gym", "--workers", "1", "--json",
           "--no-progress"]
    refused = subprocess.run(cli, capture_output=True, text=True, env=env, cwd=repo, timeout=300)
    assert refused.returncode != 0 and "embedding_shift needs the model's embedding calibration" in refused.stderr, \
        refused.stderr[-2000:]
    proc = subprocess.run(cli + ["--mpc", "embedding_shift=0"], capture_output=True, text=True, env=env, cwd=repo,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout)
    assert out["model"] == str(ensemble_dir)
    m = out["results"]["gym"]["vcnode"]
    assert m["n"] == 2 and 0.0 <= m["success_cadm"] <= 1.0 and m["safe_action_rate"] < 0.05
