"""Stages that work on any sample, whatever produced it."""
