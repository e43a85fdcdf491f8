"""The agent's drivers: thin shells between its pure logic and the links."""
