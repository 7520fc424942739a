"""Mass profiles (one family a module) and their composition; re-exported by ``jaxcab``."""
