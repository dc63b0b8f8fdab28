"""Tests of Stage I (graff.affordance)."""
