"""can_paddles"""
