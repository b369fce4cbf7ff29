"""agents/planning"""
