"""A hold that holds (issue 23): a lifted object stays put in the hand, relative to the palm, with
the default 4 N grip and the default (noisy) sensor; slip and height are the simulator's truth,
contact the controller's sensed contact."""

import pytest

from reflexviz.studies.episode import Simulation
from reflexviz.studies.hold import hold_creep

BOX = "box:0.05x0.07x0.10"
CYLINDER = "cylinder:0.03x0.12"
ELLIPSOID = "ellipsoid:0.035x0.04x0.03"
TOLERANCE_M = 0.001


@pytest.fixture(scope="module")
def sim(robot, collision):
    return Simulation(robot, collision)


def test_box_stays_put_over_a_20_s_hold(sim):
    """Before: 7.5 mm in 20 s, 0.35 mm/s and still sliding; now the hand settles within ~0.5 mm
    in the first seconds and the slip then stops."""
    r = hold_creep(BOX, 20.0, sim=sim)
    assert r.held
    assert r.creep_m < TOLERANCE_M, f"{r.creep_m * 1e3:.2f} mm in 20 s"
    assert r.hold_s == pytest.approx(20.0) and r.contact_throughout
    settled = r.creep_over(20.0) - r.creep_over(10.0)  # the slip over the last 10 s
    assert settled < 0.02e-3, f"{settled * 1e3:.3f} mm over the last 10 s (before: 3.6 mm)"


def test_without_the_scenes_noslip_and_stiff_finger_friction_the_box_slides(sim):
    """The scenes' settings are what holds it: MuJoCo's defaults back (no noslip pass, the finger
    joints' dry friction soft), the box slides as before, millimetres in 20 s."""
    def old_physics(m):
        m.opt.noslip_iterations = 0
        fingers = [m.jnt_dofadr[m.joint(sim.robot.joint_names[j]).id] for j in sim.robot.finger_joints]
        m.dof_solref[fingers] = [0.02, 1.0]
        m.dof_solimp[fingers] = [0.9, 0.95, 0.001, 0.5, 2.0]

    r = hold_creep(BOX, 20.0, sim=sim, edit=old_physics)
    assert r.held and r.creep_m > 0.005


@pytest.mark.parametrize("spec, hold_s", [(BOX, 180.0), (CYLINDER, 60.0), (ELLIPSOID, 60.0)])
@pytest.mark.slow
def test_held_objects_stay_within_a_millimetre(sim, spec, hold_s):
    """Three minutes of holding the box (one for the cylinder and the ellipsoid, to keep the
    suite short; the README's ten-minute column was measured with the same ``hold_creep``) moves it less than 1 mm in the palm frame, every finger in sensed contact."""
    r = hold_creep(spec, hold_s, sim=sim)
    assert r.held
    assert r.creep_m <= TOLERANCE_M, f"{spec}: {r.creep_m * 1e3:.2f} mm within {r.hold_s:g} s"
    assert r.hold_s == pytest.approx(hold_s) and r.contact_throughout


def test_a_hold_needs_a_positive_time(sim):
    with pytest.raises(ValueError, match="hold time"):
        hold_creep(BOX, 0.0, sim=sim)
