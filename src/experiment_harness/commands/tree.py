"""Print a strategy tree (skills, supporting strategies, layers, inhibitions, shared schemas,
evaluation metric and the paper's figures) and optionally draw it.

    python scripts/tree.py foraging [--draw tree.png] [--graph STRATEGY [--graph-png FILE]]
"""
import argparse
import sys



def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("tree", help="foraging, conflict, an installed tree, or a .py file that defines TREE")
    parser.add_argument("--draw", metavar="PNG", help="draw the tree to this image")
    parser.add_argument("--graph", metavar="STRATEGY",
                        help="also print the composed schema graph of this strategy's controller")
    parser.add_argument("--graph-png", metavar="PNG", help="draw that schema graph to this image")
    args = parser.parse_args(argv)

    from strategy_trees import display
    from experiment_harness import runconfig
    from strategy_trees.registry import UnknownTree, load_tree
    from strategy_trees.tree import TreeError

    try:
        tree = load_tree(args.tree)
        if args.graph:
            tree.strategy(args.graph)
        # Compose every strategy's controller: graph problems surface here, with file:line.
        cfg = runconfig.load(args.tree)
        graphs = {name: tree.build_graphs(name, cfg) for name in tree.names()}
        print(tree.describe())
        if args.draw:
            display.draw_tree(tree, args.draw)
            print(f"\ndrawn to {args.draw}")
        for graph in graphs.get(args.graph, []):
            print()
            print(graph.describe())
            if args.graph_png:
                graph.draw(args.graph_png)
                print(f"drawn to {args.graph_png}")
    except (UnknownTree, TreeError, runconfig.ConfigError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
