"""The trainer every training phase uses."""
