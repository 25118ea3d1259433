"""sitl_plant"""
