"""A run's output: its log and metrics, the files it writes (whole or not at all), their
names, and the signals that stop a run without losing them."""
