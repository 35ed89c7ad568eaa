"""Speed measurements of the control stack and the simulated rig, written to BENCHMARKS.md.

Run as `make bench`. Tests never assert timings; this program is where speed is measured.
Each module measures one thing; `bench.report` turns the results into markdown.
"""
