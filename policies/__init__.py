"""The search environment, baselines benchmark, A3C training and exported policies."""
