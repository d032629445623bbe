"""Built-in fixed-wing SITL that speaks MAVLink like ArduPlane (later issues)."""
