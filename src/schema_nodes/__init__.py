"""schema_nodes package."""
