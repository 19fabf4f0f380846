"""localize: fine-grained grid Markov localization with entropy gain and distance filters (paper §3.1)."""
