"""khepera_sim package."""
