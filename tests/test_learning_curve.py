"""The learning-curve benchmark's configurations: parsed, applied to params.yaml, validated."""

import pytest

from benchmarks.learning_curve import DEFAULT_CONFIGS, parse_config, train_section
from gcpo.config import ParamsError, TrainParams, load_section


def test_parse_config_reads_names_and_yaml_values():
    assert parse_config("lr=ppo.lr=0.0001,curriculum.sampler=rig") == (
        "lr", {"ppo.lr": 0.0001, "curriculum.sampler": "rig"}
    )
    assert parse_config("base=") == ("base", {})
    assert parse_config(DEFAULT_CONFIGS[1]) == ("gsde", {"ppo.use_sde": True})
    with pytest.raises(ValueError, match="NAME=KEY=VALUE"):
        parse_config("=ppo.lr=1")
    with pytest.raises(ValueError, match="is not KEY=VALUE"):
        parse_config("x=ppo.lr")


def test_train_section_applies_overrides_to_the_params_file():
    base = load_section(TrainParams, "train_gcpo", "params.yaml")
    assert train_section({}) == base
    changed = train_section({"ppo.lr": 1e-4, "curriculum.kappa": 0.5})
    assert changed.ppo.lr == 1e-4 and changed.curriculum.kappa == 0.5
    assert changed.ppo.total_steps == base.ppo.total_steps


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"ppo.lr": -1}, "train_gcpo.ppo.lr = -1.0 is out of range"),
        ({"ppo.foo": 1}, "train_gcpo.ppo.foo is not a known key"),
        ({"curriculum.sampler": "best"}, "train_gcpo.curriculum.sampler"),
    ],
)
def test_train_section_rejects_bad_overrides(overrides, message):
    with pytest.raises(ParamsError, match=message.replace(".", r"\.")):
        train_section(overrides)
