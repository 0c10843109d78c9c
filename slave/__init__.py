"""Robot side: plant, look-ahead control, world, laser, perception and the slave daemon."""

from common import native as _native

_native.check(__name__)  # a stale compiled module must not run (common/native.py)
