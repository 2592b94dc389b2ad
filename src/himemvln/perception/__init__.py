"""himemvln.perception"""
