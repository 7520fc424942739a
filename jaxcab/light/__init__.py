"""Source light profiles (one family a module) and their composition."""
