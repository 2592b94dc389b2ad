"""himemvln.memory"""
