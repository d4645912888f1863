"""The experiments' machinery: the crawler and tunnel trials, tuning, predictive ventilation, the paper's reproduction."""
