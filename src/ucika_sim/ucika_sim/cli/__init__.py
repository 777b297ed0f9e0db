"""The command-line tools: ucika-evaluate, ucika-figures, ucika-urdf and ucika-bag."""
