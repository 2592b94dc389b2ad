"""himemvln.navigator"""
