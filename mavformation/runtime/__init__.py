"""The controller process: preflight, engage, the tick loop, disengage."""
