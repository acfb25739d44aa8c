# model: targets are added by the issue that builds this folder.
