"""The vehicle link: connection strings, transports (UDP in/out, TCP, serial), framing."""
