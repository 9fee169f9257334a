"""The host side of the wire: small Protocols (Board, Scale) and their drivers."""
