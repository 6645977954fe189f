"""The offline energy kernel on real hardware data: a recorded Franka Emika Panda run
(shared/data/franka_panda_gaz2019, Gaz et al. 2019) on a 9-dof plant with a 9x7 B."""

import os
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
# The data lives beside the checkout (../shared), never in it; DRAKE_FDI_PANDA_DATA overrides.
DATA = Path(
    os.environ.get("DRAKE_FDI_PANDA_DATA", ROOT.parent / "shared" / "data" / "franka_panda_gaz2019")
)

sys.path.insert(0, str(ROOT / "examples"))
import panda_real_data  # noqa: E402

sys.path.pop(0)
try:
    panda_real_data.find_panda_urdf()
except FileNotFoundError:  # example-robot-data is in the test extra: pip install ".[test]"
    pytest.skip("needs example-robot-data's panda.urdf", allow_module_level=True)
if not (DATA / "time.txt").is_file():
    pytest.skip(
        f"no Panda data at {DATA} (the shared data folder beside the checkout, or "
        "set DRAKE_FDI_PANDA_DATA)",
        allow_module_level=True,
    )


@pytest.fixture(scope="module")
def balances():
    return (
        panda_real_data.energy_balance(DATA),
        panda_real_data.energy_balance(DATA, friction=False),
    )


def test_panda_plant_has_seven_actuators_on_nine_velocities():
    plant = panda_real_data.panda_plant()
    assert plant.num_velocities() == 9 and plant.num_actuators() == 7
    b = plant.MakeActuationMatrix()
    np.testing.assert_array_equal(b[:7], np.eye(7))
    assert not b[7:].any()


def test_energy_balance_of_the_real_run(balances):
    """Measured facts of shared/data's README, reproduced by drake_fdi's kernel."""
    with_friction, without = balances
    assert with_friction["absolute_work"] == pytest.approx(306, abs=3)
    assert with_friction["fault_energy"][-1] == pytest.approx(12, abs=1)
    assert without["fault_energy"][-1] == pytest.approx(-20, abs=1)
    r = with_friction["residual"]
    assert r.std() == pytest.approx(2.2, abs=0.2)
    assert np.abs(r).max() == pytest.approx(4.8, abs=0.2)
    # Friction modelled, the residual drifts less than without (model error, not faults).
    assert abs(with_friction["fault_energy"][-1]) < abs(without["fault_energy"][-1])
