"""Analysis of recorded and in-process episodes: arrays, metrics, tables, figures, the analyze command."""
