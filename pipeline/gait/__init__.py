"""Automatic gait-pattern selection (thesis ch. 9): MINLP search, gait maps, warm-started TO."""
