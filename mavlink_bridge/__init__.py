"""mavlink_bridge"""
