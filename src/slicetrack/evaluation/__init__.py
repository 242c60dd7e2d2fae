"""The paper's ratios (7.2), MOT metrics and proposal recall."""
