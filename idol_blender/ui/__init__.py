"""Panels (IDOL_PT_*) and drawing helpers shared by panels and preferences."""
