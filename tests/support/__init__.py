"""Test helpers shared by several test files (the hypothesis strategies; the float-against-
program torque tee)."""
