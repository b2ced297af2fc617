"""studies/campaign"""
