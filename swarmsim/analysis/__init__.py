"""Analysis: the paper's metrics (Section 5) and its scaling theory (Section 6)."""
