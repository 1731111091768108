"""Timings of the product (``hybrid-vo bench``): every stage of the pipeline (``pipeline``), the
whole ``compare`` process against a previous release (``release``), the networks and flow
backends (``frontend``), the dense map (``map``) and the synthetic world's renderer (``synth``).
Figures only compare within one machine and one run: the benchmarks that compare alternate."""
