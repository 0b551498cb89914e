"""Driving policies and learners."""
