"""strategy_layers package."""
