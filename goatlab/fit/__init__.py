"""Fitting the goat model to data: rigid alignment, scan registration, single-view RGBD fitting, the
learned shape space and batch runs."""
