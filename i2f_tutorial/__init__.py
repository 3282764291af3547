"""i2f_tutorial."""
