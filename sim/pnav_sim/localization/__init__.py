"""Monte Carlo localization (AMCL's models) on the world's occupancy grid."""

from pnav_sim.localization.mcl import (
    MAX_PARTICLES,
    MIN_PARTICLES,
    LikelihoodField,
    MclConfig,
    MonteCarloLocalization,
    PoseEstimate,
    amcl_alphas,
    pose_error,
)

__all__ = [
    "MAX_PARTICLES",
    "MIN_PARTICLES",
    "LikelihoodField",
    "MclConfig",
    "MonteCarloLocalization",
    "PoseEstimate",
    "amcl_alphas",
    "pose_error",
]
