"""SPEC §5's analysis of a study: statistics (scipy), plots (matplotlib) and the report."""
