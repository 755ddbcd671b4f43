"""``gcpo.pipeline.models.save_model``: the same model state gives the same bytes, and it loads back."""

import time
from dataclasses import replace

import torch as th

from gcpo.config import EnvParams, PPOParams
from gcpo.pipeline.models import build_kl_ppo, reproducible_sb3_zip, save_model
from gcpo.rl import KLRegularizedPPO


def test_saved_model_is_byte_reproducible_and_loads(tmp_path):
    """Two runs of the same params (two model objects, saved seconds apart) write the same bytes."""
    ppo = replace(PPOParams(), n_envs=2, n_steps=400, batch_size=200, n_epochs=1)
    models = []
    for name in ("a.zip", "b.zip"):
        model = build_kl_ppo(env=EnvParams(), ppo=ppo, seed=0)
        model.learn(total_timesteps=1600)  # finished episodes: the episode buffer holds wall-clock times
        assert len(model.ep_info_buffer) > 0
        save_model(model, tmp_path / name)
        models.append(model)
        time.sleep(2.1)  # zip timestamps have a 2-second resolution
    assert (tmp_path / "a.zip").read_bytes() == (tmp_path / "b.zip").read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.zip", "b.zip"]  # no temporaries left
    back = KLRegularizedPPO.load(str(tmp_path / "a.zip"), device="cpu")
    for k, v in models[0].policy.state_dict().items():
        assert th.equal(v, back.policy.state_dict()[k]), k
    assert back.kl_coef == models[0].kl_coef and back.n_steps == 400


def test_saved_model_does_not_depend_on_the_machine(tmp_path, monkeypatch):
    """SB3 writes the kernel's version into system_info.txt; save_model leaves that line out, so
    another machine writes the same bytes for the same weights (the package versions stay)."""
    import platform
    import zipfile

    ppo = replace(PPOParams(), n_envs=2, n_steps=400, batch_size=200, n_epochs=1)
    model = build_kl_ppo(env=EnvParams(), ppo=ppo, seed=0)
    save_model(model, tmp_path / "here.zip")
    monkeypatch.setattr(platform, "version", lambda: "#1 SMP another kernel")
    monkeypatch.setattr(platform, "platform", lambda *a, **k: "Linux-0.0.1-other-x86_64")
    save_model(model, tmp_path / "there.zip")
    assert (tmp_path / "here.zip").read_bytes() == (tmp_path / "there.zip").read_bytes()
    info = zipfile.ZipFile(tmp_path / "here.zip").read("system_info.txt").decode()
    assert "- OS:" not in info and "- Stable-Baselines3: " in info and "- PyTorch: " in info
    data = (tmp_path / "here.zip").read_bytes()
    assert reproducible_sb3_zip(data) == data  # idempotent
