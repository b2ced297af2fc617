"""studies/sweep"""
