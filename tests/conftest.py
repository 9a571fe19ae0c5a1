"""Test-suite root: with no __init__ files, this puts tests/ on sys.path for shared helpers."""
