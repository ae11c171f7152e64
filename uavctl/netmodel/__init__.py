"""Ground-side network model: pure numpy (optionally torch), no I/O, no clocks, no sockets.

Path loss (Al-Hourani A2G, ground power law), SINR, nearest-eligible association, rates, the
paper's reward and UE mobility. The rate physics is written once, in `links` (`LinkTables`:
incrementally updatable UE × base-station tables, on numpy or torch).
"""

from uavctl.netmodel.channel import (
    A2G_ENVIRONMENTS,
    GROUND_PATH_LOSS_PRESETS,
    SPEED_OF_LIGHT_M_S,
    A2GEnvironment,
    GroundPathLoss,
    a2g_path_loss_db,
    coverage_radius_m,
    dbm_to_mw,
    free_space_path_loss_db,
    ground_path_loss_db,
    los_probability,
    optimal_altitude_m,
    optimal_elevation_deg,
)
from uavctl.netmodel.links import LinkTables, association_sinr
from uavctl.netmodel.mobility import MOVES, Leg, RandomWalkMobility, Rect, UEGroup, share_inside
from uavctl.netmodel.network import (
    CandidateScorer,
    Network,
    NetworkSnapshot,
    RadioConfig,
    evaluate,
    fading_gains,
    sum_rate,
    sum_rate_batch,
)
from uavctl.netmodel.reward import paper_reward

__all__ = [
    "A2G_ENVIRONMENTS",
    "GROUND_PATH_LOSS_PRESETS",
    "MOVES",
    "SPEED_OF_LIGHT_M_S",
    "A2GEnvironment",
    "CandidateScorer",
    "GroundPathLoss",
    "Leg",
    "LinkTables",
    "Network",
    "NetworkSnapshot",
    "RadioConfig",
    "RandomWalkMobility",
    "Rect",
    "UEGroup",
    "a2g_path_loss_db",
    "association_sinr",
    "coverage_radius_m",
    "dbm_to_mw",
    "evaluate",
    "fading_gains",
    "free_space_path_loss_db",
    "ground_path_loss_db",
    "los_probability",
    "optimal_altitude_m",
    "optimal_elevation_deg",
    "paper_reward",
    "share_inside",
    "sum_rate",
    "sum_rate_batch",
]
