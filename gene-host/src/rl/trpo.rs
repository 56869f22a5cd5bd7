//! Trust Region Policy Optimization (placeholder while PPO compiles).
