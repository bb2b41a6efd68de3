"""The core's default plugins, registered like third-party ones."""
