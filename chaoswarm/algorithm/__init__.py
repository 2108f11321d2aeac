"""The paper's algorithm: territory, analyser, controller, chaotic engine, baselines."""
