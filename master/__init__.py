"""Operator side: haptic devices, the eq. (19) mapping, force rendering and the master daemon."""
