"""What a run gives: the window where its indices count (window.py), the indices (indices.py) and the results
on disk (results.py)."""
