"""Missing or corrupt inputs are one InputError naming the path; valid ones load as before."""

from __future__ import annotations

import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch as th

from gcpo.demos.dataset import ARRAY_NAMES, DemoSet, read_npz, write_npz
from gcpo.demos.rollout import Episode
from gcpo.files import InputError, MissingInputError, read_json
from gcpo.rl.policies import load_policy, load_sb3_model

RANDOM = bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8))


# ---------------------------------------------------------------------------- valid objects
def _demoset() -> DemoSet:
    rng = np.random.default_rng(1)
    eps = []
    for i, n in enumerate((5, 3, 8)):
        eps.append(Episode(index=i, seed=i, goal=rng.uniform(-1, 1, 3), success=True, length=n, reason="success",
                           observation=rng.normal(size=(n + 1, 8)).astype(np.float32),
                           achieved_goal=rng.normal(size=(n + 1, 3)).astype(np.float32),
                           desired_goal=rng.normal(size=(n + 1, 3)).astype(np.float32),
                           actions=rng.uniform(-1, 1, (n, 4)).astype(np.float32)))  # fmt: skip
    eps.append(Episode(index=3, seed=3, goal=np.zeros(3), success=False, length=4, reason="timeout",
                       observation=np.zeros((0, 8), np.float32), achieved_goal=np.zeros((0, 3), np.float32),
                       desired_goal=np.zeros((0, 3), np.float32), actions=np.zeros((0, 4), np.float32)))  # fmt: skip
    return DemoSet.from_episodes(eps, meta={"note": "loader test"})


def _policy():
    from gymnasium import spaces
    from stable_baselines3.common.policies import ActorCriticPolicy

    from gcpo.rl.policies import make_policy_kwargs

    obs = spaces.Box(-np.inf, np.inf, shape=(5,), dtype=np.float32)
    act = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    th.manual_seed(0)
    return ActorCriticPolicy(obs, act, lambda _: 1e-3, **make_policy_kwargs(log_std_init=-1.0))


@pytest.fixture(scope="module")
def valid(tmp_path_factory) -> dict[str, Path]:
    from stable_baselines3 import PPO

    root = tmp_path_factory.mktemp("valid")
    demos = _demoset().save(root / "d0")
    _policy().save(str(root / "policy.pt"))
    model = PPO("MlpPolicy", "Pendulum-v1", n_steps=16, batch_size=16, seed=0, device="cpu",
                policy_kwargs={"net_arch": [8]})  # fmt: skip
    model.save(root / "model.zip")
    (root / "metrics.json").write_text(json.dumps({"success_rate": 0.5}))
    return {"demos": demos, "policy": root / "policy.pt", "model": root / "model.zip", "metrics": root / "metrics.json"}


# ---------------------------------------------------------------------------- bad inputs
def _copy_demos(valid, tmp_path) -> Path:
    return Path(shutil.copytree(valid["demos"], tmp_path / "d0"))


def missing_demos(valid, tmp):
    return tmp / "no_such_set", "does not exist"


def empty_demos(valid, tmp):
    (tmp / "empty").mkdir()
    return tmp / "empty", "is not a demonstration set: missing demos.npz and meta.json"


def demos_is_a_file(valid, tmp):
    (tmp / "file").write_text("x")
    return tmp / "file", "not a folder"


def npz_missing(valid, tmp):
    p = _copy_demos(valid, tmp)
    (p / "demos.npz").unlink()
    return p, "is not a demonstration set: missing demos.npz"


def npz_truncated(valid, tmp):
    p = _copy_demos(valid, tmp)
    body = (p / "demos.npz").read_bytes()
    (p / "demos.npz").write_bytes(body[: len(body) // 2])
    return p, p / "demos.npz", "is truncated or not an .npz archive"


def npz_random(valid, tmp):
    p = _copy_demos(valid, tmp)
    (p / "demos.npz").write_bytes(RANDOM)
    return p, p / "demos.npz", "is truncated or not an .npz archive"


def npz_damaged_member(valid, tmp):
    p = _copy_demos(valid, tmp)
    body = bytearray((p / "demos.npz").read_bytes())
    i = body.index(b"obs_observation.npy") + 400  # inside that array's data: a CRC error
    body[i : i + 64] = bytes(64)
    (p / "demos.npz").write_bytes(bytes(body))
    return p, p / "demos.npz", "is truncated or not an .npz archive"


def npz_lacks_array(valid, tmp):
    p = _copy_demos(valid, tmp)
    arrays = read_npz(p / "demos.npz")
    del arrays["actions"]
    write_npz(p / "demos.npz", arrays)
    return p, p / "demos.npz", "lacks the arrays actions"


def npz_wrong_dtype(valid, tmp):
    p = _copy_demos(valid, tmp)
    arrays = read_npz(p / "demos.npz")
    arrays["actions"] = arrays["actions"].astype(np.float64)
    write_npz(p / "demos.npz", arrays)
    return p, p / "demos.npz", "actions has dtype <f8, expected <f4"


def npz_wrong_width(valid, tmp):
    p = _copy_demos(valid, tmp)
    arrays = read_npz(p / "demos.npz")
    arrays["obs_observation"] = arrays["obs_observation"].reshape(-1, 4)
    write_npz(p / "demos.npz", arrays)
    return p, p / "demos.npz", "obs_observation has shape"


def npz_bad_offsets(valid, tmp):
    p = _copy_demos(valid, tmp)
    arrays = read_npz(p / "demos.npz")
    arrays["offsets"] = arrays["offsets"].copy()
    arrays["offsets"][1] += 1
    write_npz(p / "demos.npz", arrays)
    return p, p / "demos.npz", "is not a consistent demonstration set: offsets"


def npz_altered(valid, tmp):
    p = _copy_demos(valid, tmp)
    arrays = read_npz(p / "demos.npz")
    arrays["actions"] = arrays["actions"] * np.float32(0.5)
    write_npz(p / "demos.npz", arrays)
    return p, "do not match the content_hash"


def meta_missing(valid, tmp):
    p = _copy_demos(valid, tmp)
    (p / "meta.json").unlink()
    return p, "is not a demonstration set: missing meta.json"


def meta_list(valid, tmp):
    p = _copy_demos(valid, tmp)
    (p / "meta.json").write_text("[1, 2, 3]\n")
    return p, p / "meta.json", "is not a JSON object with keys format, version, content_hash (it holds a JSON array)"


def meta_invalid_json(valid, tmp):
    p = _copy_demos(valid, tmp)
    (p / "meta.json").write_text('{\n  "format": "gcpo-demoset",\n  "version": 1,,\n}\n')
    return p, p / "meta.json", "is not valid JSON: line 3 column 16"


def meta_lacks_key(valid, tmp):
    p = _copy_demos(valid, tmp)
    meta = json.loads((p / "meta.json").read_text())
    del meta["content_hash"]
    (p / "meta.json").write_text(json.dumps(meta))
    return p, p / "meta.json", "(missing content_hash)"


def meta_wrong_type(valid, tmp):
    p = _copy_demos(valid, tmp)
    meta = json.loads((p / "meta.json").read_text())
    meta["info"] = ["not", "a", "dict"]
    (p / "meta.json").write_text(json.dumps(meta))
    return p, p / "meta.json", "info is a list"


def meta_wrong_format(valid, tmp):
    p = _copy_demos(valid, tmp)
    meta = json.loads((p / "meta.json").read_text())
    meta["version"] = 99
    (p / "meta.json").write_text(json.dumps(meta))
    return p, "v99 is not gcpo-demoset v1"


def policy_missing(valid, tmp):
    return tmp / "policy.pt", "does not exist"


def policy_random(valid, tmp):
    (tmp / "policy.pt").write_bytes(RANDOM)
    return tmp / "policy.pt", "is not a policy saved by gcpo (not a readable torch file"


def policy_truncated(valid, tmp):
    body = valid["policy"].read_bytes()
    (tmp / "policy.pt").write_bytes(body[: len(body) // 2])
    return tmp / "policy.pt", "is not a policy saved by gcpo (not a readable torch file"


def policy_wrong_dict(valid, tmp):
    th.save({"weights": th.zeros(3), "epoch": 4}, tmp / "policy.pt")
    return tmp / "policy.pt", "is not a policy saved by gcpo (it holds a dict with keys ['epoch', 'weights']"


def policy_tensor(valid, tmp):
    th.save(th.zeros(3), tmp / "policy.pt")
    return tmp / "policy.pt", "is not a policy saved by gcpo (it holds a Tensor"


def policy_wrong_state_dict(valid, tmp):
    saved = th.load(valid["policy"], weights_only=False)
    saved["state_dict"] = {k: v for k, v in list(saved["state_dict"].items())[1:]}
    th.save(saved, tmp / "policy.pt")
    return tmp / "policy.pt", "its state_dict does not fit the policy"


def policy_wrong_data(valid, tmp):
    saved = th.load(valid["policy"], weights_only=False)
    saved["data"] = {"no_such_argument": 1}
    th.save(saved, tmp / "policy.pt")
    return tmp / "policy.pt", "its data do not build an ActorCriticPolicy"


def model_missing(valid, tmp):
    return tmp / "model.zip", "SB3 model " + str(tmp / "model.zip") + " does not exist"


def model_random(valid, tmp):
    (tmp / "model.zip").write_bytes(RANDOM)
    return tmp / "model.zip", "is not an SB3 model zip"


def model_truncated(valid, tmp):
    body = valid["model"].read_bytes()
    (tmp / "model.zip").write_bytes(body[: len(body) // 2])
    return tmp / "model.zip", "is not an SB3 model zip"


def model_without_sb3_entries(valid, tmp):
    with zipfile.ZipFile(tmp / "model.zip", "w") as zf:
        zf.writestr("readme.txt", "hello")
    return tmp / "model.zip", "is not an SB3 model zip (it lacks the entries data, policy.pth)"


def model_bad_data(valid, tmp):
    with zipfile.ZipFile(valid["model"]) as src, zipfile.ZipFile(tmp / "model.zip", "w") as dst:
        for info in src.infolist():
            dst.writestr(info, b"{ not json" if info.filename == "data" else src.read(info))
    return tmp / "model.zip", "is an SB3 model zip that PPO cannot load"


def metrics_missing(valid, tmp):
    return tmp / "metrics.json", "does not exist"


def metrics_not_json(valid, tmp):
    (tmp / "metrics.json").write_text("success_rate: 0.5\n")
    return tmp / "metrics.json", "is not valid JSON: line 1 column 1"


def metrics_not_utf8(valid, tmp):
    (tmp / "metrics.json").write_bytes(RANDOM)
    return tmp / "metrics.json", "is not valid JSON"


def metrics_list(valid, tmp):
    (tmp / "metrics.json").write_text("[0.5]")
    return tmp / "metrics.json", "is not a JSON object (it holds a JSON array)"


def metrics_folder(valid, tmp):
    (tmp / "metrics.json").mkdir()
    return tmp / "metrics.json", "is a folder"


def _load_model(path):
    from stable_baselines3 import PPO

    return load_sb3_model(PPO, path, device="cpu")


DEMOS = [missing_demos, empty_demos, demos_is_a_file, npz_missing, npz_truncated, npz_random, npz_damaged_member,
         npz_lacks_array, npz_wrong_dtype, npz_wrong_width, npz_bad_offsets, npz_altered, meta_missing, meta_list,
         meta_invalid_json, meta_lacks_key, meta_wrong_type, meta_wrong_format]  # fmt: skip
POLICIES = [policy_missing, policy_random, policy_truncated, policy_wrong_dict, policy_tensor,
            policy_wrong_state_dict, policy_wrong_data]  # fmt: skip
MODELS = [model_missing, model_random, model_truncated, model_without_sb3_entries, model_bad_data]
METRICS = [metrics_missing, metrics_not_json, metrics_not_utf8, metrics_list, metrics_folder]

CASES = (
    [pytest.param(DemoSet.load, c, id=f"demos-{c.__name__}") for c in DEMOS]
    + [pytest.param(load_policy, c, id=f"policy-{c.__name__}") for c in POLICIES]
    + [pytest.param(_load_model, c, id=f"model-{c.__name__}") for c in MODELS]
    + [pytest.param(load_policy, c, id=f"policy-{c.__name__}") for c in MODELS if c is not model_bad_data]
    + [pytest.param(lambda p: read_json(p, "metrics"), c, id=f"json-{c.__name__}") for c in METRICS]
)


@pytest.mark.parametrize("load,case", CASES)
def test_bad_input_is_one_input_error_naming_the_path(load, case, valid, tmp_path):
    arg, *named, what = case(valid, tmp_path)  # (argument, what) or (argument, path named, what)
    path = named[0] if named else arg
    with pytest.raises(InputError) as err:
        load(arg)
    msg = str(err.value)
    assert str(path) in msg and what in msg, msg
    assert "\n" not in msg
    assert isinstance(err.value, ValueError)
    # an absent input is also a FileNotFoundError (what callers caught before)
    absent = "does not exist" in what or "is not a demonstration set: missing" in what
    assert isinstance(err.value, MissingInputError) == absent
    assert isinstance(err.value, FileNotFoundError) == absent


# ---------------------------------------------------------------------------- valid inputs
def test_valid_demoset_round_trips(valid, tmp_path):
    want = _demoset()
    back = DemoSet.load(valid["demos"])
    for name in ARRAY_NAMES:
        a, b = getattr(want, name), getattr(back, name)
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), name
    assert back.content_hash() == want.content_hash() and back.meta == {"note": "loader test"}
    again = back.save(tmp_path / "again")
    for f in ("demos.npz", "meta.json"):
        assert (again / f).read_bytes() == (valid["demos"] / f).read_bytes()
    # an empty set (no trajectories, nothing tried) is valid too
    assert DemoSet.load(DemoSet.empty().save(tmp_path / "empty")).n_trajectories == 0


def test_valid_policy_round_trips(valid):
    want = _policy()
    loaded = load_policy(valid["policy"])
    assert type(loaded) is type(want)
    got, ref = loaded.state_dict(), want.state_dict()
    assert list(got) == list(ref) and all(th.equal(got[k], ref[k]) for k in ref)
    x = th.ones(3, 5)
    with th.no_grad():
        assert th.equal(loaded._predict(x, deterministic=True), want._predict(x, deterministic=True))
    # a whole pickled policy (imitation's save_policy) loads too
    th.save(want, valid["policy"].with_name("pickled.pt"))
    assert th.equal(load_policy(valid["policy"].with_name("pickled.pt")).log_std, want.log_std)


def test_valid_sb3_model_round_trips(valid):
    from stable_baselines3 import PPO

    ours = load_sb3_model(PPO, valid["model"], device="cpu")
    plain = PPO.load(valid["model"], device="cpu")
    assert type(ours) is PPO
    a, b = ours.policy.state_dict(), plain.policy.state_dict()
    assert list(a) == list(b) and all(th.equal(a[k], b[k]) for k in a)
    pol = load_policy(valid["model"])
    assert all(th.equal(pol.state_dict()[k], a[k]) for k in a)
    assert read_json(valid["metrics"], "metrics") == {"success_rate": 0.5}
