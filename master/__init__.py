"""Operator side: haptic devices, the eq. (19) mapping, force rendering and the master daemon."""

from common import native as _native

_native.check(__name__)  # a stale compiled module must not run (common/native.py)
