"""forward_use's MPC preset option (issue 26): checked, and in the cache key only when changed."""
import pytest

from i2f_tutorial import control, experiments
from i2f_tutorial.experiments.forward_use import ForwardUseOptions


def _key(**options):
    exp = experiments.get_experiment("forward_use")
    cfg = experiments.get_profile("smoke").experiment("forward_use")
    base = {k: v for k, v in cfg.options.items() if k != "mpc_preset"}
    return exp.cache_config(cfg.replace(options={**base, **options}), "cpu", threads=1)["options"]


def test_preset_enters_the_key_only_when_changed():
    default = _key()
    assert "mpc_preset" not in default
    assert _key(mpc_preset="short") == default  # the default, given explicitly: the cached runs' keys stay
    changed = _key(mpc_preset="long")
    assert changed["mpc_preset"] == "long"
    assert {k: v for k, v in changed.items() if k != "mpc_preset"} == default


def test_presets_are_the_controls():
    assert ForwardUseOptions().mpc_preset in control.MPC_PRESETS
    for name in control.MPC_PRESETS:
        assert ForwardUseOptions(mpc_preset=name).mpc_preset == name


@pytest.mark.parametrize("bad", ["chapter 6", "", None, 3, "LONG"])
def test_bad_preset(bad):
    with pytest.raises(ValueError, match="mpc_preset"):
        ForwardUseOptions(mpc_preset=bad)
