"""Disturbance observers: estimates ``D_hat`` of the smooth part ``D`` of the disturbance (2)."""
