"""The benchmark rows that scripts/bench.py prints; the library never imports them."""
