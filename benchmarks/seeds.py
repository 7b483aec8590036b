"""Which seeds may tune a setting and which report a figure.

Every setting of the pipeline (σ_d, gates, withdrawal radius, noise levels, colour
model priors) is chosen on :data:`TUNING_SEEDS` only; every figure a benchmark reports
(README, closing notes, ``docs/benchmarks/``) comes from :data:`TEST_SEEDS`, which no
setting was tuned on. Seed 0 is what the first wave tuned on, so it is a tuning seed.
"""

#: Seeds on which settings may be chosen (sweeps, tuning runs).
TUNING_SEEDS: tuple[int, ...] = (0, 1, 2)

#: Seeds of every reported figure: never used to choose a setting.
TEST_SEEDS: tuple[int, ...] = (101, 102, 103)

#: Motions every accuracy benchmark reports, ``random`` among them.
TEST_MOTIONS: tuple[str, ...] = ("grasp_sequence", "fist", "wrist_rotation", "random")
