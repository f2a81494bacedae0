"""The heuristic's tuning: score weights and move budgets, chosen on the val_seen splits."""

from __future__ import annotations

MODEL_NAME = "heuristic"

# -- tuning (chosen on the val_seen splits; val_unseen is kept for measuring) -------------

# Score weights: unexplored places dominate, then what the place shows, then the direction.
W_UNEXPLORED = 10.0
W_GO_BACK = 3.0
W_TARGET = 8.0
W_LANDMARK = 1.5  # per landmark of the current clause (R2R) or of the target's whereabouts (REVERIE)
W_LATER_LANDMARK = 0.45  # R2R: per landmark of another clause
MAX_LANDMARK_HITS = 3  # REVERIE: a cluttered view counts no more than this many landmarks
W_CUE = 2.0
W_FORWARD = 1.0
W_AROUND = 1.5
W_LEVEL = 2.5
AVERAGE_MOVE_M = 2.0  # R2R: about 10 m in about 5 moves
MAX_REVERIE_MOVES = 12
REVERIE_PATIENCE = 8  # moves after which a target outside its room is accepted
R2R_MIN_MOVES, R2R_MAX_MOVES = 4, 6
R2R_BASE_MOVES = 4.8
R2R_MOVES_PER_CLAUSE = 0.1
R2R_MAX_STAY = 2  # moves a clause may take before its direction is given up
R2R_LANDMARK_EARLY = 1  # a final landmark in view may end the route this many moves early
