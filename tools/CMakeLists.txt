add_subdirectory(giftprep)
