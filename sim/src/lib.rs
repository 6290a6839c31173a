//! Simulated busy box (work in progress).
