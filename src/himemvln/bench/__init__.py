"""himemvln.bench"""
