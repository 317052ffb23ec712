//! Seed 000: Laplacian consensus of double integrators, controllability and observability.
