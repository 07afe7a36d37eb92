"""Studies that reproduce the paper's results (Table I, Sec. IV-C)."""
