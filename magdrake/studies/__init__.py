"""Bundled example studies (YAML), loaded by name with magdrake.study.load_study."""
