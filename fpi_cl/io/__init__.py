"""Files: tables, JSON and CSV, images (EXR, PNG), VDB volumes; atomic writes."""
