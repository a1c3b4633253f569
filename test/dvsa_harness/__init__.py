"""Test and benchmark harness (not installed): the fault suite and the long realtime graph runs.

``test/`` is on sys.path for pytest (test/conftest.py) and for the benchmarks (bench/_common.py).
"""
