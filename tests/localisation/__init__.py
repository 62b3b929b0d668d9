"""Tests of the localisation EKF and the lawnmower planner."""
