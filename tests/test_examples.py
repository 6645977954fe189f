"""The examples run and say what they claim (the README's and the docs' code blocks:
tests/test_docs_pages.py)."""

import sys
from pathlib import Path

import pytest

import drake_fdi

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.sim
def test_own_diagram_example(tmp_path):
    sys.path.insert(0, str(ROOT / "examples"))
    try:
        import own_diagram
    finally:
        sys.path.pop(0)
    out = own_diagram.simulate()
    assert 3.0 <= out["detection_time"][-1, 0] < 4.0  # joint 2 rests on 3.0-3.25 s
    assert out["status"][-1, 0] == drake_fdi.Status.ISOLATED
    j = out["labels"].index("J2-f2")
    assert out["magnitude"][-1, j] == pytest.approx(0.05, rel=1e-3)
    assert out["diagnosis"].isolated_faults == pytest.approx({"J2-f2": 0.05}, rel=1e-3)


@pytest.mark.parametrize("name", ["ur5_campaign.yaml", "ur5_campaign_excitation.yaml"])
def test_the_your_robot_campaigns_load_beside_the_urdf(name, tmp_path):
    """docs/your_robot.md's campaigns: beside example-robot-data's UR5 URDF, as it ships,
    each loads, and its base Scenario builds the six-joint UR5 under its own names."""
    from drake_fdi.campaign import load_campaign
    from drake_fdi.scenario import scenario_diagram
    from robots import UR5_URDF, find_robot_file

    (tmp_path / "ur5_robot.urdf").write_text(find_robot_file(UR5_URDF).read_text())
    (tmp_path / name).write_text((ROOT / "examples" / "your_robot" / name).read_text())
    config = load_campaign(tmp_path / name)
    assert config.runs == 200 and config.commissioning.calibration_runs == 3
    plant = scenario_diagram(config.base).plant
    assert plant.num_actuators() == 6
    joints = [plant.get_joint_actuator(i).joint().name() for i in plant.GetJointActuatorIndices()]
    assert joints == [
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    ]


def test_the_your_robot_campaign_without_its_urdf_says_so(tmp_path):
    from drake_fdi.campaign import load_campaign

    name = "ur5_campaign.yaml"
    (tmp_path / name).write_text((ROOT / "examples" / "your_robot" / name).read_text())
    with pytest.raises(ValueError, match="ur5_robot.urdf"):
        load_campaign(tmp_path / name)
