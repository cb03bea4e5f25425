"""The live console: FastAPI routes, the WebSocket protocol and the asyncio control loop."""
