"""One save/load protocol for both model families (protocols.PersistentModel, protocols.load_model).

Per-joint GPs (InverseDynamicsGP, ForwardDynamicsGP) and Lagrangian models (LIPModel, LagrangianGP, LSEModel)
write files that begin with one header (``i2f_model``, ``class``, ``module``, ``format``) and load through one
function that reads the class off the file. Files written before the header (``tests/golden/model_files/``,
written at 74e0da5 by ``tests/golden/capture_model_files.py``) load as before, to the same predictions.
"""
from __future__ import annotations

import io
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from i2f_tutorial import estimators, protocols, robots
from i2f_tutorial.lagrangian import EnergyModel, EnergyModelIO, LIPModel, load_energy_model
from i2f_tutorial.lse import LagrangianGP, LSEModel
from i2f_tutorial.models import ForwardDynamicsGP, InverseDynamicsGP
from i2f_tutorial.protocols import (MODEL_CLASSES, MODEL_FILE_HEADER, PersistentModel, SavableModel, load_model,
                                    read_model_file)

GOLDEN = Path(__file__).resolve().parents[1] / "golden"
sys.path.insert(0, str(GOLDEN))
import capture_model_files as capture  # noqa: E402

OLD = GOLDEN / "model_files"
CLASSES = {"inverse_gip": InverseDynamicsGP, "inverse_sp_prior": InverseDynamicsGP, "forward_se": ForwardDynamicsGP,
           "lip": LIPModel, "lse": LSEModel, "lip_function_space": LagrangianGP}


@pytest.fixture(scope="module")
def small():
    return capture.data()


@pytest.fixture(scope="module")
def fitted(small):
    robot, train, _ = small
    return {stem: make(robot).fit(train) for stem, make in capture.cases().items()}


def _roundtrip(model, robot, loader=load_model):
    buf = io.BytesIO()
    model.save(buf)
    buf.seek(0)
    return loader(buf, robot)


def test_the_golden_files_cover_every_saved_class_and_predate_the_header():
    assert set(CLASSES) == set(capture.cases())
    for stem, cls in CLASSES.items():
        state = read_model_file(OLD / f"{stem}.pt")
        assert state["class"] == cls.__name__ and "i2f_model" not in state and "module" not in state
        assert state["format"] == cls.file_format


@pytest.mark.parametrize("stem", sorted(CLASSES))
def test_an_old_file_loads_through_every_entry_point_to_the_same_predictions(small, stem):
    robot, _, test = small
    want = np.load(OLD / "predictions.npz")[stem]
    cls = CLASSES[stem]
    loaders = [load_model, cls.load, PersistentModel.load]
    if issubclass(cls, EnergyModel):
        loaders += [load_energy_model, EnergyModel.load]
    for load in loaders:
        model = load(OLD / f"{stem}.pt", robot)
        assert type(model) is cls
        np.testing.assert_allclose(capture.predict(model, test), want, rtol=1e-12, atol=0)
    # written again, it has the header and predicts the same bits as the old file's model
    again = _roundtrip(model, robot)
    np.testing.assert_array_equal(capture.predict(again, test), capture.predict(model, test))


@pytest.mark.parametrize("stem", sorted(CLASSES))
def test_a_new_file_has_the_header_and_load_model_gives_identical_predictions(small, fitted, stem, tmp_path):
    robot, _, test = small
    model = fitted[stem]
    assert isinstance(model, PersistentModel) and isinstance(model, SavableModel)
    model.save(tmp_path / "m.pt")
    state = read_model_file(tmp_path / "m.pt")
    cls = type(model)
    assert {k: state[k] for k in ("i2f_model", "class", "module", "format")} == {
        "i2f_model": MODEL_FILE_HEADER, "class": cls.__name__, "module": cls.__module__, "format": cls.file_format}
    assert {k: state[k] for k in protocols.model_file_header(cls)} == protocols.model_file_header(cls)
    for load in (load_model, cls.load):
        back = load(tmp_path / "m.pt", robot)
        assert type(back) is cls
        np.testing.assert_array_equal(capture.predict(back, test), capture.predict(model, test))


def test_the_header_is_the_classes_own_fields_plus_four_entries(fitted):
    for model in fitted.values():
        buf = io.BytesIO()
        model.save(buf)
        buf.seek(0)
        state = read_model_file(buf)
        body = model._file_state()
        # plus the rows forward_model checks Inverse2Forward on (an inverse model's fit sample)
        sample = {"fit_sample"} if getattr(model, "fit_sample_", None) is not None else set()
        assert set(state) == set(body) | {"i2f_model", "class", "module", "format"} | sample
        assert sample or getattr(model, "dynamics", "") != "inverse"


def test_load_model_options_reach_the_class_loader(small, fitted, tmp_path):
    robot, _, test = small
    fitted["inverse_gip"].save(tmp_path / "gip.pt")
    f32 = load_model(tmp_path / "gip.pt", robot, dtype="float32", device="cpu")
    assert f32.dtype == torch.float32
    np.testing.assert_allclose(capture.predict(f32, test), capture.predict(fitted["inverse_gip"], test), rtol=1e-3,
                               atol=1e-3)
    fitted["lip"].save(tmp_path / "lip.pt")
    assert type(load_model(tmp_path / "lip.pt", robot, device="cpu")) is LIPModel
    with pytest.raises(TypeError):
        load_model(tmp_path / "lip.pt", robot, dtype="float32")  # a GP's option, not a Lagrangian model's


def test_a_family_base_loads_its_own_family_only(small, fitted, tmp_path):
    robot, _, _ = small
    fitted["lse"].save(tmp_path / "lse.pt")
    fitted["inverse_gip"].save(tmp_path / "gip.pt")
    assert type(EnergyModel.load(tmp_path / "lse.pt", robot)) is LSEModel
    assert type(LagrangianGP.load(tmp_path / "lse.pt", robot)) is LSEModel  # a subclass's file
    with pytest.raises(ValueError, match="not one of the EnergyModel models"):
        load_energy_model(tmp_path / "gip.pt", robot)
    with pytest.raises(ValueError, match="not a LIPModel of format 1"):
        LIPModel.load(tmp_path / "lse.pt", robot)
    with pytest.raises(ValueError, match="not a ForwardDynamicsGP of format 2"):
        ForwardDynamicsGP.load(tmp_path / "gip.pt", robot)
    with pytest.raises(ValueError, match="not a InverseDynamicsGP"):
        InverseDynamicsGP.load(tmp_path / "lse.pt", robot)


def test_load_model_refuses_junk_unknown_classes_other_formats_and_other_robots(small, fitted, tmp_path):
    robot, _, _ = small
    (tmp_path / "junk.pt").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="junk.pt is not a valid i2f_tutorial model file"):
        load_model(tmp_path / "junk.pt", robot)
    torch.save({"class": "Something", "format": 1}, tmp_path / "foreign.pt")
    with pytest.raises(ValueError, match="holds a 'Something', not a model class known here.*InverseDynamicsGP"):
        load_model(tmp_path / "foreign.pt", robot)
    torch.save({"i2f_model": 1, "class": "Mine", "module": "my_lab.models", "format": 1}, tmp_path / "mine.pt")
    with pytest.raises(ValueError, match="module 'my_lab.models': import it first"):
        load_model(tmp_path / "mine.pt", robot)  # a module outside the library is never imported from a file
    torch.save({"format": 1}, tmp_path / "nameless.pt")
    with pytest.raises(ValueError, match="names no model class"):
        load_model(tmp_path / "nameless.pt", robot)
    state = read_model_file(OLD / "lip.pt")
    torch.save({**state, "format": 99}, tmp_path / "future.pt")
    with pytest.raises(ValueError, match="LIPModel of format 99, not a LIPModel of format 1"):
        load_model(tmp_path / "future.pt", robot)
    for stem in ("inverse_gip", "lip"):
        with pytest.raises(ValueError, match="saved for 'panda-2dof' with 2 DoF"):
            load_model(OLD / f"{stem}.pt", robots.load("panda", dof=3))


def test_the_older_names_still_work(small, fitted, tmp_path):
    from i2f_tutorial.lagrangian import _base
    from i2f_tutorial.models import _persist

    robot, _, test = small
    assert EnergyModelIO is EnergyModel and _base.EnergyModelIO is EnergyModel
    gip = fitted["inverse_gip"]
    _persist.save_state(gip, tmp_path / "gip.pt")
    back = _persist.load_state(InverseDynamicsGP, tmp_path / "gip.pt", robot)
    np.testing.assert_array_equal(capture.predict(back, test), capture.predict(gip, test))
    lip = _roundtrip(fitted["lip"], robot, load_energy_model)
    np.testing.assert_array_equal(capture.predict(lip, test), capture.predict(fitted["lip"], test))


def test_a_model_class_of_your_own_follows_the_same_protocol(small, tmp_path):
    robot, _, _ = small

    class ConstantTorque(PersistentModel):
        file_format = 1

        def __init__(self, robot, value=0.0):
            self.robot, self.value = robot, float(value)

        def _file_state(self):
            return {"value": self.value, "dof": int(self.robot.dof)}

        @classmethod
        def _from_file(cls, state, path, robot, device="cpu"):
            if state["dof"] != robot.dof:
                raise ValueError("another robot")
            return cls(robot, state["value"])

    try:
        ConstantTorque(robot, 2.5).save(tmp_path / "c.pt")
        assert read_model_file(tmp_path / "c.pt")["module"] == __name__
        back = load_model(tmp_path / "c.pt", robot)
        assert type(back) is ConstantTorque and back.value == 2.5
        assert type(ConstantTorque.load(tmp_path / "c.pt", robot)) is ConstantTorque
    finally:
        MODEL_CLASSES.pop("ConstantTorque", None)


def test_an_estimator_loads_its_saved_models_through_load_model(small, fitted, tmp_path):
    robot, _, test = small
    fitted["inverse_gip"].save(tmp_path / "gip.pt")
    fitted["forward_se"].save(tmp_path / "fd.pt")
    fitted["lip"].save(tmp_path / "lip.pt")
    gip = estimators.get_estimator("gip").load(tmp_path / "gip.pt", robot)
    np.testing.assert_array_equal(capture.predict(gip, test), capture.predict(fitted["inverse_gip"], test))
    assert type(estimators.get_estimator("lip").load(tmp_path / "lip.pt", robot)) is LIPModel
    assert type(estimators.get_estimator("se_fd").load(tmp_path / "fd.pt", robot)) is ForwardDynamicsGP
    with pytest.raises(ValueError, match="forward dynamics; estimator 'se' learns the inverse"):
        estimators.get_estimator("se").load(tmp_path / "fd.pt", robot)
    with pytest.raises(TypeError, match="not saved"):
        estimators.get_estimator("ls").load(tmp_path / "gip.pt", robot)


def test_save_creates_a_missing_folder(tmp_path, panda2):
    """A fit that took minutes is never lost to a folder that does not exist yet."""
    from i2f_tutorial import data
    from i2f_tutorial.models import InverseDynamicsGP

    ds = data.simulate(panda2, 1.0, seed=0)
    model = InverseDynamicsGP(panda2, "gip", n_subset=50, iterations=2, lbfgs_iterations=0, progress=False).fit(ds)
    path = tmp_path / "new" / "deeper" / "gip.pt"
    model.save(path)
    again = InverseDynamicsGP.load(path, panda2)
    np.testing.assert_array_equal(again.predict(ds.q, ds.qd, ds.qdd), model.predict(ds.q, ds.qd, ds.qdd))
