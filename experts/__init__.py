"""Experts of the payload task: the non-normalized GNE game and its MCP solver (:mod:`experts.mcp`)."""
