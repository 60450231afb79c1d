"""Instruction parser, curriculum stages, tokeniser and the instruction node."""
