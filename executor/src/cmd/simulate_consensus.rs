//! `phalanx simulate` for seed-000 scenarios (`model = "double-integrator"`).
