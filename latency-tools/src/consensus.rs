//! Outputs of seed-000 consensus simulations: CSV, summary and plots.
