"""The paper's experiments (issue 18): one module per experiment, cached, resumable."""
