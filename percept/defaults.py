"""Default settings of training, the estimator and the shift score: one home, free of torch.

The dataclasses that use them (:class:`percept.train.TrainConfig`,
:class:`percept.model.EstimatorConfig`, :class:`percept.familiarity.FamiliarityConfig`) and the
command line's defaults both read them from here, so that ``grasp-belief --help`` shows the
values the code runs with without importing torch.
"""

from __future__ import annotations

# Training (the paper's Sec. 2.4 and Table 2 where it gives them)
LR = 1e-3  # peak learning rate
ALPHA = 1e-3  # weight of the eq. 13 baseline's squared error
BETA = 0.5  # beta of the beta-nll loss
AUG_LOG10_SIGMA = (-4.0, -1.0)  # Sec. 2.4: augmentation noise sigma log-uniform on 1e-4 .. 0.1 (rad, rad/s)

# The estimator
HIDDEN = 256  # LSTM units (Table 2)
POOL = 1  # samples averaged into one LSTM input sample within a chunk (1: the paper's 33 K input)

# The nearest-neighbour shift score
NEIGHBOURS = 5  # nearest reference episodes averaged
STD_FLOOR = 5e-3  # floor on a feature's reference spread (rad, rad/s)
