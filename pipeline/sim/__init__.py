"""Whole-body validation in PyBullet (issue 13): scene, Talos controller, metrics, episodes."""
