"""Tracking every person (UKF or particle filter, global nearest neighbour), the target, its re-identifier."""
