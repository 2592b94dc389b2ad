"""himemvln.agent"""
