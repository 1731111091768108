"""Shipped trained weights, each with a model card."""
