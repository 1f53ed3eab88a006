"""Test suite of eulerian_vesicle."""
