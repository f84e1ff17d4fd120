"""Helpers shared by several test modules (import them as ``from helpers.linear import ...``;
tests/conftest.py puts the tests folder on sys.path)."""
