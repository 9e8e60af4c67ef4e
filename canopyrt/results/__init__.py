"""Results: plots and reports built from canopyrt models and simulation outputs."""
