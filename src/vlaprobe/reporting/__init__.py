"""Reporting: the paper's tables (``tables``), their plots (``plots``), rollout videos (``videos``),
candidate filmstrips (``filmstrips``) and the run's one-page summary (``summary``)."""
