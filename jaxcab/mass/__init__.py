"""Mass profiles (one family a module) and their composition."""
