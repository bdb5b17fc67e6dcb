"""The view/fusion split: the compact wire format of one view's maps (docs/split.md)."""
