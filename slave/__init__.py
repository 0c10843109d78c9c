"""Robot side: plant, look-ahead control, world, laser, perception and the slave daemon."""
