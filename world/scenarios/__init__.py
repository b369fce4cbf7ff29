"""world/scenarios"""
