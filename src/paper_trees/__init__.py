"""The paper's two strategy trees, built with the methodology of `strategy_trees`.

`foraging` (Figure IV) and `conflict` (Figure VII) declare their strategies, layers and
schemas; `shared` holds the schemas both trees reuse; `vision` and `localization` are the
image processing and the position sense behind them.
"""
