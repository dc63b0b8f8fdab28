"""A scripted grasping expert with privileged state: graff's physics check.

:class:`ScriptedExpert` reads the object's pose, its geometry and the ground-truth affordance
points from the environment (``env.unwrapped``) and grasps from above in five phases:

1. **approach**: the palm moves (joint-space interpolation to an inverse-kinematics
   solution) to a pre-grasp pose above the grasp, palm down, fingers and thumb pre-shaped to
   point down on either side of the grasp centre; over an object whose top the straight
   move would sweep an open fingertip into (a tall object), it first rises straight up
   until the fingertips clear the top, then moves over;
2. **descend**: the palm moves straight down until the tips skim the table (or the palm
   clears the object's top), then settles;
3. **close**: fingertips and thumb tip sweep level towards each other across the object
   (the palm rises and falls with the fingers' arc so the tips stay at the same height);
4. **squeeze**: the distal joints and the thumb flex past contact: the servo errors set the
   grip force;
5. **lift**: the palm rises straight up and holds until the episode ends.

Where to grasp is planned once per episode (:func:`grasp_candidates`): among candidate
centres on the affordance region and hand yaws the arm can reach, the planner prefers those
whose object cross-section fits between the open tips and whose tips descend clear of the
object, nearest the object's centre of mass, and for an elongated region (a handle) a palm
lying across it. Geometry alone cannot tell which grasp will hold (a handle slips, a heavy
head tips the object), so the expert *rehearses*: it runs the best-ranked distinct grasps,
in turn, in a noise-free copy of the scene from the episode's first state, and executes the
first one that lifts and holds the object (the best-ranked one if none does). Where no
palm-down grasp holds (a handle on the far side of the hand's reach), it rehearses grasps
with the palm rolled about the fingers' axis (``ExpertConfig.rolls``), approaching along the
palm normal. Nothing is tuned per object.

The arm is driven with MuJoCo's Jacobians: damped least squares on the six arm joints and the
two wrist joints (``mj_jac`` on a point of the palm), solved on a scratch
:class:`mujoco.MjData`, so the controller never touches the simulation state.
"""

from graff.baselines.expert.config import ExpertConfig, Phase
from graff.baselines.expert.controller import ScriptedExpert
from graff.baselines.expert.planning import GraspPlan, HandGeometry, grasp_candidates

__all__ = [
    "ExpertConfig",
    "GraspPlan",
    "HandGeometry",
    "Phase",
    "ScriptedExpert",
    "grasp_candidates",
]
