"""The paper's own setting (free camera): figures, claims, layout search, reproduction."""
