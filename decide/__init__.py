"""Decisions on beliefs: fusion over repeated grasps, the grip rule, costs and planners (re-probe, grip, hand over).

Works on :class:`Belief` values only (numpy and scipy): importing it loads neither torch nor
MuJoCo, nor the ``sim``, ``percept`` or ``scenarios`` packages.
"""

from decide.active import (
    ActivePlanner,
    ActiveResult,
    Probe,
    ProfileErrorModel,
    SingleProfile,
    run_active_object,
    run_active_policy,
)
from decide.bank import BANK_SCHEMA, ProbeBank, estimate_rho
from decide.beliefs import PROB_SUM_TOL, SHAPES, TYPICAL_SHIFT, Belief, shape_index
from decide.calibration import CALIBRATION_BINS, SHAPE_KEY, ReadingCalibration, ShapeReadingCalibration
from decide.closed_loop import (
    FusedPrefixes,
    ObjectResult,
    paired_cost_difference,
    reprobe_value_check,
    run_object,
    run_policy,
    success_reliability,
    summarise,
)
from decide.env import ENV_ID, ENV_ID_ACTIVE, ENV_ID_V1, ActiveRegraspEnv, RegraspAbstainEnv, RegraspEnv, register
from decide.fusion import SHAPE_PROB_FLOOR, fuse
from decide.grip import GripChoice, grip_rule, optimal_window_low, success_probability
from decide.outcome import (
    ABSTAIN_COST_SWEEP,
    C_ABSTAIN,
    C_FAIL,
    C_PROBE,
    DEFAULT_WINDOW,
    F_HOLD_N,
    WINDOW_SWEEP,
    CostConfig,
    GripConfig,
    Outcome,
    contact_force,
    grip_outcome,
    realised_cost,
    realised_reward,
)
from decide.planners import (
    DEFAULT_ABSTAIN_BELOW,
    DEFAULT_MAX_PROBES,
    PLANNERS,
    Abstain,
    Action,
    ExpectedCostPlanner,
    FixedProbesPlanner,
    Grip,
    OraclePlanner,
    Planner,
    Reprobe,
    ThresholdPlanner,
    make_planner,
)
from decide.profile_fusion import ProfileCorrelation, estimate_profile_correlation, fuse_profiles
from decide.profile_sources import DEFAULT_PROFILE, ProfileBanks
from decide.sources import BankSource, MixedSource, ObjectTruth, ProbeOrders, ProbeSource
from decide.success_calibration import SuccessCalibration

register()  # grasp_belief/Regrasp-v0, -v1 and ActiveRegrasp-v0 are available as soon as decide is imported

__all__ = [
    "DEFAULT_PROFILE",
    "ENV_ID_ACTIVE",
    "ActivePlanner",
    "ActiveRegraspEnv",
    "ActiveResult",
    "Probe",
    "ProfileBanks",
    "ProfileErrorModel",
    "CALIBRATION_BINS",
    "ReadingCalibration",
    "SHAPE_KEY",
    "ShapeReadingCalibration",
    "SingleProfile",
    "SuccessCalibration",
    "run_active_object",
    "run_active_policy",
    "ABSTAIN_COST_SWEEP",
    "BANK_SCHEMA",
    "C_ABSTAIN",
    "DEFAULT_ABSTAIN_BELOW",
    "ENV_ID",
    "ENV_ID_V1",
    "TYPICAL_SHIFT",
    "Abstain",
    "MixedSource",
    "RegraspAbstainEnv",
    "BankSource",
    "FusedPrefixes",
    "ObjectResult",
    "ObjectTruth",
    "ProbeBank",
    "ProbeOrders",
    "ProbeSource",
    "ProfileCorrelation",
    "RegraspEnv",
    "estimate_profile_correlation",
    "estimate_rho",
    "run_object",
    "run_policy",
    "summarise",
    "paired_cost_difference",
    "reprobe_value_check",
    "success_reliability",
    "C_FAIL",
    "C_PROBE",
    "DEFAULT_MAX_PROBES",
    "DEFAULT_WINDOW",
    "F_HOLD_N",
    "PLANNERS",
    "PROB_SUM_TOL",
    "SHAPES",
    "SHAPE_PROB_FLOOR",
    "WINDOW_SWEEP",
    "Action",
    "Belief",
    "CostConfig",
    "ExpectedCostPlanner",
    "FixedProbesPlanner",
    "Grip",
    "GripChoice",
    "GripConfig",
    "OraclePlanner",
    "Outcome",
    "Planner",
    "Reprobe",
    "ThresholdPlanner",
    "contact_force",
    "fuse",
    "fuse_profiles",
    "grip_outcome",
    "grip_rule",
    "make_planner",
    "optimal_window_low",
    "realised_cost",
    "realised_reward",
    "shape_index",
    "success_probability",
]
