"""forward_use's MPC options added for issue 26: checked, and in the cache key only when changed."""
import pytest

from i2f_tutorial import experiments
from i2f_tutorial.experiments.forward_use import ForwardUseOptions


def _key(**options):
    exp = experiments.get_experiment("forward_use")
    cfg = experiments.get_profile("smoke").experiment("forward_use")
    cfg = cfg.replace(options={**cfg.options, **options})
    return exp.cache_config(cfg, "cpu", threads=1)["options"]


def test_new_options_enter_the_key_only_when_changed():
    default = _key()
    assert "mpc_derivatives" not in default and "mpc_w_qd" not in default
    assert _key(mpc_derivatives="fd", mpc_w_qd=10.0) == default  # the defaults, given explicitly
    changed = _key(mpc_derivatives="auto", mpc_w_qd=0.0)
    assert changed["mpc_derivatives"] == "auto" and changed["mpc_w_qd"] == 0.0
    assert {k: v for k, v in changed.items() if k not in ("mpc_derivatives", "mpc_w_qd")} == default


@pytest.mark.parametrize("bad", [dict(mpc_derivatives="exact"), dict(mpc_derivatives=None), dict(mpc_w_qd=-1.0),
                                 dict(mpc_w_qd=float("nan")), dict(mpc_w_qd=True), dict(mpc_w_qd="10")])
def test_bad_mpc_options(bad):
    with pytest.raises(ValueError, match="mpc_"):
        ForwardUseOptions(**bad)
