"""The batched engine: N independent runs of one scenario structure stepped together."""
