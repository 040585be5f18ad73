"""Shared test settings: headless matplotlib and a fixed thread count."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("OMP_NUM_THREADS", "1")
