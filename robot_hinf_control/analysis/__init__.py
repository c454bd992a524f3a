"""From recorded runs to numbers and figures (pure core): bag loading and topic resolution,
command pairing, metrics and the dissipation residual, report tables, figures."""
