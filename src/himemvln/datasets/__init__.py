"""himemvln.datasets"""
