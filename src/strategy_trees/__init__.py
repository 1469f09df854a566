"""The methodology: trees of self-contained strategies, their layers, and viability tests.

`tree` declares strategy trees as data (design phase), `composition` turns a strategy's
layers into one robot's schema graph (implementation phase), `viability` compares a
strategy with its predecessor (evaluation phase), `registry` finds trees by name or file,
`display` draws trees and graphs.
"""
