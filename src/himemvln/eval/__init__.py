"""himemvln.eval"""
