"""Operating status recognition (Section 3.1): the fuzzy engine and recognizers."""
